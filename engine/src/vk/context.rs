//! The Vulkan instance, device and compute queue that every pass runs on.
//!
//! Place in the frame: under everything. `Context::new` creates its own instance (with the
//! Khronos validation layer and a debug messenger when asked) and picks a device;
//! `Context::from_external` wraps an application's own instance and device without taking
//! ownership. Drop order: every buffer, pipeline and pool keeps a `Context` handle, so the device,
//! the messenger and the instance (in that order) are destroyed when the last of them is gone.

use std::ffi::{c_void, CStr, CString};
use std::rc::Rc;
use std::sync::{Arc, Mutex};

use ash::vk;

use crate::error::{Error, Result, VkContext};

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

/// Which device to run on.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum DeviceSelector {
    /// A discrete GPU if there is one, then integrated, virtual, and last a CPU device.
    #[default]
    Best,
    /// The n-th device in the loader's order (as `dofray devices` lists them).
    Index(usize),
    /// The first device whose name contains this text (case-insensitive).
    Name(String),
}

impl std::str::FromStr for DeviceSelector {
    type Err = std::convert::Infallible;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        Ok(match s.parse::<usize>() {
            Ok(i) => DeviceSelector::Index(i),
            Err(_) => DeviceSelector::Name(s.to_string()),
        })
    }
}

/// What a device is, as listed to the user and written into every report.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct DeviceInfo {
    /// Index in the loader's order (`DeviceSelector::Index`).
    pub index: usize,
    /// The device's name, as the driver reports it.
    pub name: String,
    /// Device type (discrete, integrated, virtual, CPU), as Vulkan names it.
    pub kind: String,
    /// Driver name and version string.
    pub driver: String,
    /// Vulkan version the device supports (major.minor.patch).
    pub api_version: String,
    /// Why the engine cannot use it, if it cannot.
    pub unsupported: Option<String>,
}

/// Options for a context the engine creates itself.
#[derive(Clone, Debug, Default)]
pub struct ContextDesc {
    /// Khronos validation layer + debug messenger; every warning and error is recorded.
    pub validation: bool,
    /// Which device to run on.
    pub device: DeviceSelector,
}

/// Validation messages recorded by the debug messenger (warnings and errors only).
#[derive(Clone, Default)]
pub struct ValidationLog(Arc<Mutex<Vec<String>>>);

impl ValidationLog {
    /// Every message recorded so far.
    pub fn messages(&self) -> Vec<String> {
        self.0.lock().map(|m| m.clone()).unwrap_or_default()
    }
}

/// The debug messenger the engine installs with validation on: warnings and errors of the
/// validation, general and performance kinds, each appended to the `Mutex<Vec<String>>` that
/// `log` points to. For an application that makes its own instance (`dofray view` does) and
/// wants the same record: `log` must stay alive until the messenger and the instance that
/// call back through it are destroyed.
pub fn validation_messenger_info<'a>(log: *const Mutex<Vec<String>>) -> vk::DebugUtilsMessengerCreateInfoEXT<'a> {
    vk::DebugUtilsMessengerCreateInfoEXT::default()
        .message_severity(vk::DebugUtilsMessageSeverityFlagsEXT::WARNING | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR)
        .message_type(
            vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                | vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
        )
        .pfn_user_callback(Some(debug_callback))
        .user_data(log as *mut c_void)
}

unsafe extern "system" fn debug_callback(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    if data.is_null() || user.is_null() {
        return vk::FALSE;
    }
    let msg = unsafe { (*data).message_as_c_str() }
        .map(|m| m.to_string_lossy().into_owned())
        .unwrap_or_default();
    let log = unsafe { &*(user as *const Mutex<Vec<String>>) };
    if let Ok(mut l) = log.lock() {
        l.push(format!("[{severity:?}] {msg}"));
    }
    vk::FALSE
}

/// The validation log as the debug callback sees it: a raw `Arc` reference, released when this
/// drops (after the messenger and the instance that call back through it are gone).
struct LogPtr(*const Mutex<Vec<String>>);

impl Drop for LogPtr {
    fn drop(&mut self) {
        unsafe { drop(Arc::from_raw(self.0)) };
    }
}

/// The instance a context created itself, with its debug messenger: destroyed when dropped,
/// which `ContextInner` does after destroying its device. Leaked instead when `leak` is set.
struct OwnedInstance {
    instance: ash::Instance,
    /// Keeps the loader library loaded until the instance is destroyed (it drops last).
    _entry: ash::Entry,
    messenger: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    /// Keeps the log alive for the callback's raw pointer until the instance is destroyed.
    log: Option<LogPtr>,
    leak: bool,
}

impl Drop for OwnedInstance {
    fn drop(&mut self) {
        if self.leak {
            std::mem::forget(self.log.take());
            return;
        }
        unsafe {
            if let Some((loader, messenger)) = self.messenger.take() {
                loader.destroy_debug_utils_messenger(messenger, None);
            }
            self.instance.destroy_instance(None);
        }
        // `log` goes after this body: vkDestroyInstance may still report through it.
    }
}

/// Instance, device, queue and the few properties the passes need: a shared handle. Every GPU
/// object (buffer, pipeline, descriptor pool, command pool) keeps a clone, so that the device
/// and instance are destroyed only after the last object made on them is gone, whatever the
/// order in which their owners drop. Clones are cheap (a reference count); the engine is
/// single-threaded, so the count is not atomic.
#[derive(Clone)]
pub struct Context(Rc<ContextInner>);

impl std::ops::Deref for Context {
    type Target = ContextInner;
    fn deref(&self) -> &ContextInner {
        &self.0
    }
}

/// What a [`Context`] shares: its fields are read through the handle (`ctx.device`).
pub struct ContextInner {
    /// Set when a submission timed out and may still be running: from then on nothing the
    /// device might be using is destroyed (buffers, memory, pipelines, the device itself are
    /// leaked instead), since destroying it under a running command buffer crashes the driver.
    pub abandoned: std::sync::atomic::AtomicBool,
    /// The loaded Vulkan library's entry points.
    pub entry: ash::Entry,
    /// The instance (the context's own, or the application's).
    pub instance: ash::Instance,
    /// The physical device the context runs on (its properties, features and memory types).
    pub physical_device: vk::PhysicalDevice,
    /// The logical device every object is created on.
    pub device: ash::Device,
    /// The compute queue every submission goes to.
    pub queue: vk::Queue,
    /// Queue family index of `queue` (for command pools).
    pub queue_family: u32,
    /// What the device is, as listed to the user.
    pub info: DeviceInfo,
    /// Nanoseconds per timestamp tick; `None` when the queue has no timestamps.
    pub timestamp_period_ns: Option<f64>,
    /// The device's limits (workgroup counts, buffer ranges) that dispatches are checked against.
    pub limits: vk::PhysicalDeviceLimits,
    /// Validation messages (empty without validation).
    pub validation: ValidationLog,
    /// Object names and command-buffer labels, when the instance has VK_EXT_debug_utils.
    pub debug_utils: Option<ash::ext::debug_utils::Device>,
    sync2: Sync2,
    /// `Some` for a context that created its instance and device (`new`), which it destroys;
    /// `None` for an application's own (`from_external`).
    owned: Option<OwnedInstance>,
}

/// `vkCmdPipelineBarrier2`: core in 1.3, from VK_KHR_synchronization2 in 1.2.
enum Sync2 {
    Core,
    Khr(ash::khr::synchronization2::Device),
}

fn version_string(v: u32) -> String {
    format!("{}.{}.{}", vk::api_version_major(v), vk::api_version_minor(v), vk::api_version_patch(v))
}

fn load_entry() -> Result<ash::Entry> {
    unsafe { ash::Entry::load() }.map_err(|e| Error::Loader(format!("cannot load the Vulkan loader (libvulkan): {e}")))
}

/// What the engine needs of a device; `Err` says what is missing.
fn check_support(instance: &ash::Instance, pd: vk::PhysicalDevice) -> std::result::Result<u32, String> {
    let props = unsafe { instance.get_physical_device_properties(pd) };
    if props.api_version < vk::API_VERSION_1_2 {
        return Err(format!("Vulkan {} < 1.2", version_string(props.api_version)));
    }
    let families = unsafe { instance.get_physical_device_queue_family_properties(pd) };
    let family = families
        .iter()
        .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE))
        .ok_or("no compute queue")? as u32;
    let mut f12 = vk::PhysicalDeviceVulkan12Features::default();
    let mut s2 = vk::PhysicalDeviceSynchronization2Features::default();
    let mut f2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut f12).push_next(&mut s2);
    unsafe { instance.get_physical_device_features2(pd, &mut f2) };
    let f = f2.features;
    let mut missing = Vec::new();
    if f.shader_int64 == 0 {
        missing.push("shaderInt64");
    }
    if f12.shader_buffer_int64_atomics == 0 {
        missing.push("shaderBufferInt64Atomics");
    }
    if s2.synchronization2 == 0 {
        missing.push("synchronization2");
    }
    // The passes read their parameters through subgroupBroadcastFirst (glsl/common/scene.glsl)
    // and sum tallies with subgroupAdd (glsl/primary/peel_common.glsl).
    let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
    let mut p2 = vk::PhysicalDeviceProperties2::default().push_next(&mut subgroup);
    unsafe { instance.get_physical_device_properties2(pd, &mut p2) };
    let ops = vk::SubgroupFeatureFlags::BASIC | vk::SubgroupFeatureFlags::BALLOT | vk::SubgroupFeatureFlags::ARITHMETIC;
    if !subgroup.supported_stages.contains(vk::ShaderStageFlags::COMPUTE) || !subgroup.supported_operations.contains(ops) {
        missing.push("subgroup basic, ballot and arithmetic operations in compute shaders");
    }
    if !missing.is_empty() {
        return Err(format!("missing features: {}", missing.join(", ")));
    }
    Ok(family)
}

fn describe(instance: &ash::Instance, index: usize, pd: vk::PhysicalDevice) -> DeviceInfo {
    let props = unsafe { instance.get_physical_device_properties(pd) };
    let mut driver = vk::PhysicalDeviceDriverProperties::default();
    let mut p2 = vk::PhysicalDeviceProperties2::default().push_next(&mut driver);
    unsafe { instance.get_physical_device_properties2(pd, &mut p2) };
    let name = props.device_name_as_c_str().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let driver_name = driver.driver_name_as_c_str().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let driver_info = driver.driver_info_as_c_str().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    DeviceInfo {
        index,
        name,
        kind: format!("{:?}", props.device_type),
        driver: format!("{driver_name} {driver_info}").trim().to_string(),
        api_version: version_string(props.api_version),
        unsupported: check_support(instance, pd).err(),
    }
}

/// Lists every device the loader sees, usable or not.
pub fn list_devices() -> Result<Vec<DeviceInfo>> {
    let entry = load_entry()?;
    let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_2);
    let instance = unsafe { entry.create_instance(&vk::InstanceCreateInfo::default().application_info(&app), None) }
        .vk("vkCreateInstance")?;
    let result = unsafe { instance.enumerate_physical_devices() }
        .vk("vkEnumeratePhysicalDevices")
        .map(|pds| pds.iter().enumerate().map(|(i, &pd)| describe(&instance, i, pd)).collect());
    unsafe { instance.destroy_instance(None) };
    result
}

fn type_rank(t: vk::PhysicalDeviceType) -> u32 {
    match t {
        vk::PhysicalDeviceType::DISCRETE_GPU => 0,
        vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
        vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
        vk::PhysicalDeviceType::CPU => 3,
        _ => 4,
    }
}

impl Context {
    /// Creates its own instance (with validation when asked) and a device on the device `desc`
    /// selects.
    pub fn new(desc: &ContextDesc) -> Result<Self> {
        let entry = load_entry()?;
        let available_layers = unsafe { entry.enumerate_instance_layer_properties() }.vk("vkEnumerateInstanceLayerProperties")?;
        let available_exts =
            unsafe { entry.enumerate_instance_extension_properties(None) }.vk("vkEnumerateInstanceExtensionProperties")?;
        let has_ext = |name: &CStr| available_exts.iter().any(|e| e.extension_name_as_c_str() == Ok(name));
        let mut layers: Vec<*const i8> = Vec::new();
        if desc.validation {
            if !available_layers.iter().any(|l| l.layer_name_as_c_str() == Ok(VALIDATION_LAYER)) {
                return Err(Error::Loader(
                    "validation was requested but VK_LAYER_KHRONOS_validation is not installed (Debian: vulkan-validationlayers)".into(),
                ));
            }
            layers.push(VALIDATION_LAYER.as_ptr());
        }
        // With validation on, the layer provides debug utils even where the loader lacks it.
        let debug_utils = desc.validation || has_ext(ash::ext::debug_utils::NAME);
        let mut exts: Vec<*const i8> = Vec::new();
        if debug_utils {
            exts.push(ash::ext::debug_utils::NAME.as_ptr());
        }
        let log = ValidationLog::default();
        let app_name = CString::new("dofray").unwrap();
        let app = vk::ApplicationInfo::default()
            .application_name(&app_name)
            .engine_name(&app_name)
            .api_version(vk::API_VERSION_1_3);
        let log_ptr = LogPtr(Arc::into_raw(log.0.clone()));
        let mut messenger_info = validation_messenger_info(log_ptr.0);
        let mut info = vk::InstanceCreateInfo::default()
            .application_info(&app)
            .enabled_layer_names(&layers)
            .enabled_extension_names(&exts);
        if desc.validation {
            // Also catches messages from vkCreateInstance / vkDestroyInstance themselves.
            info = info.push_next(&mut messenger_info);
        }
        // Each object is owned as soon as it exists: an early return destroys what was made.
        let instance = unsafe { entry.create_instance(&info, None) }.vk("vkCreateInstance")?;
        let mut owned = OwnedInstance { instance: instance.clone(), _entry: entry.clone(), messenger: None, log: None, leak: false };
        if desc.validation {
            let loader = ash::ext::debug_utils::Instance::new(&entry, &instance);
            let messenger = unsafe { loader.create_debug_utils_messenger(&messenger_info, None) }.vk("vkCreateDebugUtilsMessengerEXT")?;
            owned.messenger = Some((loader, messenger));
            owned.log = Some(log_ptr);
        }
        let (pd, device, family, info) = Self::create_device(entry.clone(), instance.clone(), desc, debug_utils)?;
        let mut ctx = Self::assemble(entry, instance, pd, device, family, info, debug_utils);
        ctx.owned = Some(owned);
        ctx.validation = log;
        Ok(Context(Rc::new(ctx)))
    }

    fn create_device(
        _entry: ash::Entry,
        instance: ash::Instance,
        desc: &ContextDesc,
        _debug_utils: bool,
    ) -> Result<(vk::PhysicalDevice, ash::Device, u32, DeviceInfo)> {
        let pds = unsafe { instance.enumerate_physical_devices() }.vk("vkEnumeratePhysicalDevices")?;
        if pds.is_empty() {
            return Err(Error::NoDevice("the Vulkan loader lists no devices (is mesa-vulkan-drivers installed?)".into()));
        }
        let infos: Vec<DeviceInfo> = pds.iter().enumerate().map(|(i, &pd)| describe(&instance, i, pd)).collect();
        let chosen = match &desc.device {
            DeviceSelector::Index(i) => {
                let info = infos.get(*i).ok_or_else(|| {
                    Error::NoDevice(format!("device index {i} out of range: the loader lists {} device(s)", infos.len()))
                })?;
                if let Some(why) = &info.unsupported {
                    return Err(Error::NoDevice(format!("device {i} ({}) cannot run dofray: {why}", info.name)));
                }
                *i
            }
            DeviceSelector::Name(n) => {
                let lower = n.to_lowercase();
                let matching: Vec<&DeviceInfo> = infos.iter().filter(|d| d.name.to_lowercase().contains(&lower)).collect();
                let first = matching.first().ok_or_else(|| {
                    let names: Vec<&str> = infos.iter().map(|d| d.name.as_str()).collect();
                    Error::NoDevice(format!("no device name contains {n:?}; devices: {names:?}"))
                })?;
                if let Some(why) = &first.unsupported {
                    return Err(Error::NoDevice(format!("device {} ({}) cannot run dofray: {why}", first.index, first.name)));
                }
                first.index
            }
            DeviceSelector::Best => {
                let mut usable: Vec<&DeviceInfo> = infos.iter().filter(|d| d.unsupported.is_none()).collect();
                usable.sort_by_key(|d| {
                    let props = unsafe { instance.get_physical_device_properties(pds[d.index]) };
                    (type_rank(props.device_type), d.index)
                });
                let best = usable.first().ok_or_else(|| {
                    let why: Vec<String> =
                        infos.iter().map(|d| format!("{}: {}", d.name, d.unsupported.clone().unwrap_or_default())).collect();
                    Error::NoDevice(why.join("; "))
                })?;
                best.index
            }
        };
        let pd = pds[chosen];
        let family = check_support(&instance, pd).map_err(Error::NoDevice)?;
        let props = unsafe { instance.get_physical_device_properties(pd) };
        let core13 = props.api_version >= vk::API_VERSION_1_3;
        let priorities = [1.0f32];
        let queue_info = [vk::DeviceQueueCreateInfo::default().queue_family_index(family).queue_priorities(&priorities)];
        let mut f12 = vk::PhysicalDeviceVulkan12Features::default().shader_buffer_int64_atomics(true);
        let mut s2 = vk::PhysicalDeviceSynchronization2Features::default().synchronization2(true);
        let features = vk::PhysicalDeviceFeatures::default().shader_int64(true);
        let mut exts: Vec<*const i8> = Vec::new();
        if !core13 {
            exts.push(ash::khr::synchronization2::NAME.as_ptr());
        }
        let info = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queue_info)
            .enabled_features(&features)
            .enabled_extension_names(&exts)
            .push_next(&mut f12)
            .push_next(&mut s2);
        let device = unsafe { instance.create_device(pd, &info, None) }.vk("vkCreateDevice")?;
        Ok((pd, device, family, infos[chosen].clone()))
    }

    #[allow(clippy::too_many_arguments)]
    fn assemble(
        entry: ash::Entry,
        instance: ash::Instance,
        physical_device: vk::PhysicalDevice,
        device: ash::Device,
        queue_family: u32,
        info: DeviceInfo,
        debug_utils: bool,
    ) -> ContextInner {
        let props = unsafe { instance.get_physical_device_properties(physical_device) };
        let families = unsafe { instance.get_physical_device_queue_family_properties(physical_device) };
        let valid_bits = families.get(queue_family as usize).map(|f| f.timestamp_valid_bits).unwrap_or(0);
        let timestamp_period_ns =
            (valid_bits > 0 && props.limits.timestamp_compute_and_graphics == vk::TRUE).then_some(props.limits.timestamp_period as f64);
        let queue = unsafe { device.get_device_queue(queue_family, 0) };
        let sync2 = if props.api_version >= vk::API_VERSION_1_3 {
            Sync2::Core
        } else {
            Sync2::Khr(ash::khr::synchronization2::Device::new(&instance, &device))
        };
        let debug_utils = debug_utils.then(|| ash::ext::debug_utils::Device::new(&instance, &device));
        ContextInner {
            abandoned: std::sync::atomic::AtomicBool::new(false),
            entry,
            instance,
            physical_device,
            device,
            queue,
            queue_family,
            info,
            timestamp_period_ns,
            limits: props.limits,
            validation: ValidationLog::default(),
            debug_utils,
            sync2,
            owned: None,
        }
    }

    /// Wraps an application's own instance and device. The application keeps ownership: dropping
    /// the context destroys nothing of theirs. The device must have been created with
    /// `synchronization2`, `shaderInt64` and `shaderBufferInt64Atomics` enabled (and, below
    /// Vulkan 1.3, the VK_KHR_synchronization2 extension), and `queue_family` must support
    /// compute. `debug_utils` says whether the instance has VK_EXT_debug_utils enabled.
    ///
    /// # Safety
    /// The handles must be valid and outlive the engine.
    pub unsafe fn from_external(
        entry: ash::Entry,
        instance: ash::Instance,
        physical_device: vk::PhysicalDevice,
        device: ash::Device,
        queue_family: u32,
        debug_utils: bool,
    ) -> Result<Self> {
        let found = check_support(&instance, physical_device).map_err(Error::NoDevice)?;
        let families = unsafe { instance.get_physical_device_queue_family_properties(physical_device) };
        let ok = families.get(queue_family as usize).is_some_and(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE));
        if !ok {
            return Err(Error::NoDevice(format!("queue family {queue_family} has no compute queue (family {found} has)")));
        }
        let info = describe(&instance, 0, physical_device);
        Ok(Context(Rc::new(Self::assemble(entry, instance, physical_device, device, queue_family, info, debug_utils))))
    }
}

impl ContextInner {

    /// `vkCmdPipelineBarrier2`, through the core or the KHR entry point.
    pub fn cmd_barrier2(&self, cb: vk::CommandBuffer, dep: &vk::DependencyInfo) {
        unsafe {
            match &self.sync2 {
                Sync2::Core => self.device.cmd_pipeline_barrier2(cb, dep),
                Sync2::Khr(k) => k.cmd_pipeline_barrier2(cb, dep),
            }
        }
    }

    /// Names a Vulkan object for the validation layer and debuggers.
    pub fn set_name<H: vk::Handle>(&self, handle: H, name: &str) {
        if let Some(du) = &self.debug_utils {
            if let Ok(cname) = CString::new(name) {
                let info = vk::DebugUtilsObjectNameInfoEXT::default().object_handle(handle).object_name(&cname);
                let _ = unsafe { du.set_debug_utils_object_name(&info) };
            }
        }
    }

    /// Messages the validation layer has reported so far.
    pub fn validation_messages(&self) -> Vec<String> {
        self.validation.messages()
    }
}

impl ContextInner {
    /// Whether a timed-out submission may still be running (see `abandoned`).
    pub fn is_abandoned(&self) -> bool {
        self.abandoned.load(std::sync::atomic::Ordering::Relaxed)
    }
}

impl Drop for ContextInner {
    fn drop(&mut self) {
        let abandoned = self.is_abandoned();
        let Some(owned) = self.owned.as_mut() else { return };
        // A timed-out submission may still be running: the device and instance are leaked
        // rather than destroyed under it.
        if abandoned {
            owned.leak = true;
            return;
        }
        unsafe {
            let _ = self.device.device_wait_idle();
            self.device.destroy_device(None);
        }
        // `owned` drops after this body: the messenger, then the instance.
    }
}
