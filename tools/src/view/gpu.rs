//! The Vulkan objects the window needs around the engine: an instance with the surface
//! extensions (and the validation layer with `--validate`), the window's surface, a device with
//! VK_KHR_swapchain and the features the engine asks of an application's device, and the engine
//! itself on that device (`Engine::from_external`). Place: created once when the window exists;
//! dropped last, after the swapchain.

use std::ffi::CStr;
use std::sync::{Arc, Mutex};

use ash::vk;
use dofray_engine::{Engine, Error};
use winit::raw_window_handle::{HasDisplayHandle, HasWindowHandle};

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

pub type Log = Arc<Mutex<Vec<String>>>;

pub struct Gpu {
    /// `Some` until drop: the engine goes before the device it renders on.
    pub engine: Option<Engine>,
    /// Keeps the Vulkan loader loaded until the instance is destroyed.
    #[allow(dead_code)]
    entry: ash::Entry,
    pub instance: ash::Instance,
    pub physical_device: vk::PhysicalDevice,
    pub device: ash::Device,
    pub queue: vk::Queue,
    pub queue_family: u32,
    pub surface_loader: ash::khr::surface::Instance,
    pub surface: vk::SurfaceKHR,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT, *const Mutex<Vec<String>>)>,
    /// `shaderStorageImageWriteWithoutFormat` is on: the compute present path may write the
    /// swapchain's BGRA images.
    pub storage_without_format: bool,
    /// Validation messages (warnings and errors), printed to stderr when the viewer ends.
    pub log: Log,
}

fn vkerr(call: &'static str) -> impl Fn(vk::Result) -> Error {
    move |result| Error::Vulkan { call, result }
}

impl Gpu {
    pub fn new(window: &winit::window::Window, validate: bool, device: Option<&str>) -> Result<Gpu, Box<dyn std::error::Error>> {
        let entry = unsafe { ash::Entry::load() }.map_err(|e| format!("cannot load the Vulkan loader: {e}"))?;
        let display = window.display_handle()?.as_raw();
        let mut exts: Vec<*const i8> = ash_window::enumerate_required_extensions(display).map_err(vkerr("enumerate_required_extensions"))?.to_vec();
        let mut layers: Vec<*const i8> = Vec::new();
        if validate {
            let available = unsafe { entry.enumerate_instance_layer_properties() }.map_err(vkerr("vkEnumerateInstanceLayerProperties"))?;
            if !available.iter().any(|l| l.layer_name_as_c_str() == Ok(VALIDATION_LAYER)) {
                return Err("validation was requested but VK_LAYER_KHRONOS_validation is not installed (Debian: vulkan-validationlayers)".into());
            }
            layers.push(VALIDATION_LAYER.as_ptr());
            exts.push(ash::ext::debug_utils::NAME.as_ptr());
        }
        let app = vk::ApplicationInfo::default().application_name(c"dofray view").engine_name(c"dofray").api_version(vk::API_VERSION_1_3);
        let log: Log = Arc::default();
        let log_ptr = Arc::into_raw(log.clone());
        // The engine's own messenger: the same messages, recorded the same way.
        let mut messenger_info = dofray_engine::vk::context::validation_messenger_info(log_ptr);
        let mut info = vk::InstanceCreateInfo::default().application_info(&app).enabled_layer_names(&layers).enabled_extension_names(&exts);
        if validate {
            info = info.push_next(&mut messenger_info);
        }
        let instance = unsafe { entry.create_instance(&info, None) }.map_err(vkerr("vkCreateInstance"))?;
        let debug = if validate {
            let loader = ash::ext::debug_utils::Instance::new(&entry, &instance);
            let m = unsafe { loader.create_debug_utils_messenger(&messenger_info, None) }.map_err(vkerr("vkCreateDebugUtilsMessengerEXT"))?;
            Some((loader, m, log_ptr))
        } else {
            unsafe { drop(Arc::from_raw(log_ptr)) };
            None
        };
        let surface_loader = ash::khr::surface::Instance::new(&entry, &instance);
        let surface = unsafe { ash_window::create_surface(&entry, &instance, display, window.window_handle()?.as_raw(), None) }.map_err(vkerr("create_surface"))?;
        let base = Base { instance, debug, surface_loader, surface };
        let made = (|| -> Result<(vk::PhysicalDevice, u32, (ash::Device, bool)), Box<dyn std::error::Error>> {
            let (pd, family) = pick_device(&base, device)?;
            Ok((pd, family, create_device(&base.instance, pd, family)?))
        })();
        let (physical_device, queue_family, (device, storage_without_format)) = match made {
            Ok(m) => m,
            Err(e) => {
                base.destroy();
                return Err(e);
            }
        };
        let engine = unsafe { Engine::from_external(entry.clone(), base.instance.clone(), physical_device, device.clone(), queue_family, validate, None) };
        let engine = match engine {
            Ok(e) => e,
            Err(e) => {
                unsafe { device.destroy_device(None) };
                base.destroy();
                return Err(e.into());
            }
        };
        let queue = unsafe { device.get_device_queue(queue_family, 0) };
        let Base { instance, debug, surface_loader, surface } = base;
        Ok(Gpu { engine: Some(engine), entry, instance, physical_device, device, queue, queue_family, surface_loader, surface, debug, storage_without_format, log })
    }

    pub fn engine(&mut self) -> &mut Engine {
        self.engine.as_mut().expect("the engine lives until drop")
    }

    pub fn validation_messages(&self) -> usize {
        self.log.lock().map(|l| l.len()).unwrap_or(0)
    }
}

/// What exists before the device: destroyed in reverse on a failed start and in `Gpu::drop`.
struct Base {
    instance: ash::Instance,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT, *const Mutex<Vec<String>>)>,
    surface_loader: ash::khr::surface::Instance,
    surface: vk::SurfaceKHR,
}

impl Base {
    fn destroy(self) {
        unsafe {
            self.surface_loader.destroy_surface(self.surface, None);
            if let Some((loader, m, ptr)) = self.debug {
                loader.destroy_debug_utils_messenger(m, None);
                self.instance.destroy_instance(None);
                drop(Arc::from_raw(ptr));
            } else {
                self.instance.destroy_instance(None);
            }
        }
    }
}

/// The device `--device` names (index or part of its name), else the first discrete GPU, else
/// the first one listed, among those with a queue family that computes and presents to the surface.
fn pick_device(base: &Base, wanted: Option<&str>) -> Result<(vk::PhysicalDevice, u32), Box<dyn std::error::Error>> {
    let pds = unsafe { base.instance.enumerate_physical_devices() }.map_err(vkerr("vkEnumeratePhysicalDevices"))?;
    let mut candidates = Vec::new();
    for (i, &pd) in pds.iter().enumerate() {
        let props = unsafe { base.instance.get_physical_device_properties(pd) };
        let name = props.device_name_as_c_str().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if let Some(w) = wanted {
            let by_index = w.parse::<usize>().ok() == Some(i);
            if !by_index && !name.to_lowercase().contains(&w.to_lowercase()) {
                continue;
            }
        }
        let families = unsafe { base.instance.get_physical_device_queue_family_properties(pd) };
        let family = (0..families.len() as u32).find(|&f| {
            families[f as usize].queue_flags.contains(vk::QueueFlags::COMPUTE)
                && unsafe { base.surface_loader.get_physical_device_surface_support(pd, f, base.surface) }.unwrap_or(false)
        });
        if let Some(f) = family {
            let rank = if props.device_type == vk::PhysicalDeviceType::DISCRETE_GPU { 0 } else { 1 };
            candidates.push((rank, i, pd, f));
        }
    }
    candidates.sort_by_key(|c| (c.0, c.1));
    candidates.first().map(|c| (c.2, c.3)).ok_or_else(|| match wanted {
        Some(w) => format!("no device matching {w:?} can present to the window").into(),
        None => "no Vulkan device can present to the window".into(),
    })
}

/// The device with VK_KHR_swapchain and what `Context::from_external` requires of it (and
/// storage image writes without a format, where the device has them: the compute present path).
fn create_device(instance: &ash::Instance, pd: vk::PhysicalDevice, family: u32) -> Result<(ash::Device, bool), Error> {
    let props = unsafe { instance.get_physical_device_properties(pd) };
    let without_format = unsafe { instance.get_physical_device_features(pd) }.shader_storage_image_write_without_format == vk::TRUE;
    let priorities = [1.0f32];
    let queue_info = [vk::DeviceQueueCreateInfo::default().queue_family_index(family).queue_priorities(&priorities)];
    let mut f12 = vk::PhysicalDeviceVulkan12Features::default().shader_buffer_int64_atomics(true);
    let mut s2 = vk::PhysicalDeviceSynchronization2Features::default().synchronization2(true);
    let features = vk::PhysicalDeviceFeatures::default().shader_int64(true).shader_storage_image_write_without_format(without_format);
    let mut exts: Vec<*const i8> = vec![ash::khr::swapchain::NAME.as_ptr()];
    if props.api_version < vk::API_VERSION_1_3 {
        exts.push(ash::khr::synchronization2::NAME.as_ptr());
    }
    let info = vk::DeviceCreateInfo::default()
        .queue_create_infos(&queue_info)
        .enabled_features(&features)
        .enabled_extension_names(&exts)
        .push_next(&mut f12)
        .push_next(&mut s2);
    unsafe { instance.create_device(pd, &info, None) }.map(|d| (d, without_format)).map_err(vkerr("vkCreateDevice"))
}

impl Drop for Gpu {
    fn drop(&mut self) {
        unsafe {
            let _ = self.device.device_wait_idle();
        }
        drop(self.engine.take());
        unsafe { self.device.destroy_device(None) };
        let base = Base {
            instance: self.instance.clone(),
            debug: self.debug.take(),
            surface_loader: self.surface_loader.clone(),
            surface: self.surface,
        };
        base.destroy();
    }
}
