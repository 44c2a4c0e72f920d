//! An application that owns its Vulkan instance and device lends them to the engine
//! (`Engine::from_external`), renders a frame, drops the engine and then destroys its own
//! handles: the engine destroys nothing of the caller's. The device must enable
//! `synchronization2`, `shaderInt64` and `shaderBufferInt64Atomics`, and have a compute queue.
//!
//! ```sh
//! cargo run --release -p dofray-engine --example external_device -- scenes/sphere_mirror.toml
//! ```

use ash::vk;
use dofray_engine::{scene, Engine, RenderSettings};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let scene_path = std::env::args().nth(1).unwrap_or_else(|| "scenes/sphere_mirror.toml".into());
    let scene = scene::file::load_scene(scene_path.as_ref())?;
    unsafe {
        // The application's own instance and device.
        let entry = ash::Entry::load()?;
        let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_3);
        let instance = entry.create_instance(&vk::InstanceCreateInfo::default().application_info(&app), None)?;
        let physical = *instance.enumerate_physical_devices()?.first().ok_or("no Vulkan device")?;
        let family = instance
            .get_physical_device_queue_family_properties(physical)
            .iter()
            .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE))
            .ok_or("no compute queue")? as u32;
        let priority = [1.0];
        let queues = [vk::DeviceQueueCreateInfo::default().queue_family_index(family).queue_priorities(&priority)];
        let mut vulkan12 = vk::PhysicalDeviceVulkan12Features::default().shader_buffer_int64_atomics(true);
        let mut vulkan13 = vk::PhysicalDeviceVulkan13Features::default().synchronization2(true);
        let features = vk::PhysicalDeviceFeatures::default().shader_int64(true);
        let info = vk::DeviceCreateInfo::default().queue_create_infos(&queues).enabled_features(&features).push_next(&mut vulkan12).push_next(&mut vulkan13);
        let device = instance.create_device(physical, &info, None)?;

        // The engine borrows them; no debug-utils messenger of its own here.
        let result = (|| -> Result<(), Box<dyn std::error::Error>> {
            let mut engine = Engine::from_external(entry.clone(), instance.clone(), physical, device.clone(), family, false, None)?;
            let frame = engine.render_scene(&scene, &RenderSettings { width: 160, height: 120, lens_samples: 4, ..RenderSettings::default() })?;
            let mean = frame.pixels.iter().fold([0.0f64; 3], |m, p| [m[0] + p[0] as f64, m[1] + p[1] as f64, m[2] + p[2] as f64]);
            let n = frame.pixels.len() as f64;
            println!("rendered {}x{} on {}: mean RGB {:.4} {:.4} {:.4}", frame.width, frame.height, engine.device_info().name, mean[0] / n, mean[1] / n, mean[2] / n);
            Ok(())
        })();

        // The engine is gone: the device is still the application's, and it destroys it.
        device.device_wait_idle()?;
        device.destroy_device(None);
        instance.destroy_instance(None);
        result
    }
}
