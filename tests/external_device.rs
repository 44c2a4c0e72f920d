//! An application that owns its Vulkan instance and device hands them to the engine, renders,
//! drops the engine, and then destroys its own handles: proof that the engine borrowed them and
//! destroyed nothing of the caller's. The caller's instance has the validation layer and a
//! messenger of its own, which must stay silent.

use std::ffi::c_void;
use std::sync::Mutex;

use ash::vk;
use dofray_engine::{Engine, RenderSettings};
use dofray_tests::*;

static MESSAGES: Mutex<Vec<String>> = Mutex::new(Vec::new());

unsafe extern "system" fn callback(
    _severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    _user: *mut c_void,
) -> vk::Bool32 {
    let msg = unsafe { (*data).message_as_c_str() }.map(|m| m.to_string_lossy().into_owned()).unwrap_or_default();
    MESSAGES.lock().unwrap().push(msg);
    vk::FALSE
}

#[test]
fn the_engine_runs_on_a_callers_device_and_leaves_it_alive() {
    unsafe {
        let entry = ash::Entry::load().expect("Vulkan loader");
        let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_3);
        let layers = [c"VK_LAYER_KHRONOS_validation".as_ptr()];
        let exts = [ash::ext::debug_utils::NAME.as_ptr()];
        let instance = entry
            .create_instance(&vk::InstanceCreateInfo::default().application_info(&app).enabled_layer_names(&layers).enabled_extension_names(&exts), None)
            .expect("instance");
        let du = ash::ext::debug_utils::Instance::new(&entry, &instance);
        let messenger = du
            .create_debug_utils_messenger(
                &vk::DebugUtilsMessengerCreateInfoEXT::default()
                    .message_severity(vk::DebugUtilsMessageSeverityFlagsEXT::WARNING | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR)
                    .message_type(vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION | vk::DebugUtilsMessageTypeFlagsEXT::GENERAL)
                    .pfn_user_callback(Some(callback)),
                None,
            )
            .expect("messenger");
        let pd = instance.enumerate_physical_devices().unwrap()[0];
        let family = instance
            .get_physical_device_queue_family_properties(pd)
            .iter()
            .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE))
            .unwrap() as u32;
        let prio = [1.0];
        let queues = [vk::DeviceQueueCreateInfo::default().queue_family_index(family).queue_priorities(&prio)];
        let mut f12 = vk::PhysicalDeviceVulkan12Features::default().shader_buffer_int64_atomics(true);
        let mut f13 = vk::PhysicalDeviceVulkan13Features::default().synchronization2(true);
        let features = vk::PhysicalDeviceFeatures::default().shader_int64(true);
        let device = instance
            .create_device(
                pd,
                &vk::DeviceCreateInfo::default().queue_create_infos(&queues).enabled_features(&features).push_next(&mut f12).push_next(&mut f13),
                None,
            )
            .expect("device");

        let scene = parse(
            r#"
[camera]
position = [0.0, 0.0, 3.0]
target = [0.0, 0.0, 0.0]
yfov_degrees = 40.0
[environment]
type = "constant"
color = [0.0, 0.0, 0.0]
[[object]]
shape = "sphere"
radius = 0.5
material = { kind = "unlit", base_color = [0.25, 0.5, 1.0] }
"#,
        );
        let mut engine = Engine::from_external(entry.clone(), instance.clone(), pd, device.clone(), family, true, None).expect("engine on the caller's device");
        let f = engine.render_scene(&scene, &RenderSettings { width: 32, height: 24, lens_samples: 2, ..RenderSettings::default() }).unwrap();
        assert_eq!(pixel(&f, 16, 12), [0.25, 0.5, 1.0]);
        drop(engine);

        // Still ours, still alive: a fence round trip on the caller's device works.
        let fence = device.create_fence(&vk::FenceCreateInfo::default().flags(vk::FenceCreateFlags::SIGNALED), None).expect("device still usable");
        device.wait_for_fences(&[fence], true, u64::MAX).unwrap();
        device.destroy_fence(fence, None);
        device.destroy_device(None);
        du.destroy_debug_utils_messenger(messenger, None);
        instance.destroy_instance(None);
    }
    let m = MESSAGES.lock().unwrap();
    assert!(m.is_empty(), "validation messages: {m:#?}");
}
