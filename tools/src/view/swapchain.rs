//! The present pass: the swapchain of the window's surface, and each frame's copy of the composed
//! 8-bit image (tone-mapped accumulation plus readout, made on the host) from a host-visible
//! buffer into the acquired swapchain image, which is then presented. Place: after the batch of
//! lens samples, once a frame. Handles out-of-date and suboptimal swapchains (recreated at the
//! surface's current extent) and zero extents (a minimized window: nothing is presented).
//!
//! The copy path works on every surface (transfer-destination use is all it asks); a compute
//! pass writing the swapchain image as a storage image is not implemented.

use ash::vk;

use super::gpu::Gpu;

pub enum Presented {
    Shown,
    /// The swapchain no longer matches the surface: recreated; nothing shown this frame.
    Recreated,
    /// Zero extent (minimized): nothing to present.
    Hidden,
}

pub struct Swapchain {
    loader: ash::khr::swapchain::Device,
    swapchain: vk::SwapchainKHR,
    images: Vec<vk::Image>,
    pub extent: vk::Extent2D,
    pub format: vk::Format,
    staging: vk::Buffer,
    staging_memory: vk::DeviceMemory,
    staging_ptr: *mut u8,
    staging_size: u64,
    pool: vk::CommandPool,
    cmd: vk::CommandBuffer,
    acquired: vk::Semaphore,
    /// One a swapchain image: the present waits on the copy into that image.
    copied: Vec<vk::Semaphore>,
    fence: vk::Fence,
}

fn check(call: &'static str) -> impl Fn(vk::Result) -> dofray_engine::Error {
    move |result| dofray_engine::Error::Vulkan { call, result }
}

type R<T> = Result<T, dofray_engine::Error>;

impl Swapchain {
    pub fn new(gpu: &Gpu, wanted: (u32, u32)) -> R<Swapchain> {
        let d = &gpu.device;
        let loader = ash::khr::swapchain::Device::new(&gpu.instance, d);
        let pool = unsafe { d.create_command_pool(&vk::CommandPoolCreateInfo::default().queue_family_index(gpu.queue_family).flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER), None) }
            .map_err(check("vkCreateCommandPool"))?;
        let cmd = unsafe { d.allocate_command_buffers(&vk::CommandBufferAllocateInfo::default().command_pool(pool).command_buffer_count(1)) }.map_err(check("vkAllocateCommandBuffers"))?[0];
        let acquired = unsafe { d.create_semaphore(&vk::SemaphoreCreateInfo::default(), None) }.map_err(check("vkCreateSemaphore"))?;
        let fence = unsafe { d.create_fence(&vk::FenceCreateInfo::default().flags(vk::FenceCreateFlags::SIGNALED), None) }.map_err(check("vkCreateFence"))?;
        let mut sc = Swapchain {
            loader,
            swapchain: vk::SwapchainKHR::null(),
            images: Vec::new(),
            extent: vk::Extent2D { width: 0, height: 0 },
            format: vk::Format::B8G8R8A8_UNORM,
            staging: vk::Buffer::null(),
            staging_memory: vk::DeviceMemory::null(),
            staging_ptr: std::ptr::null_mut(),
            staging_size: 0,
            pool,
            cmd,
            acquired,
            copied: Vec::new(),
            fence,
        };
        sc.recreate(gpu, wanted)?;
        Ok(sc)
    }

    /// (Re)creates the swapchain at the surface's extent (`wanted` where the surface leaves it
    /// to the application). A zero extent leaves no swapchain.
    pub fn recreate(&mut self, gpu: &Gpu, wanted: (u32, u32)) -> R<()> {
        let d = &gpu.device;
        unsafe { d.device_wait_idle() }.map_err(check("vkDeviceWaitIdle"))?;
        let caps = unsafe { gpu.surface_loader.get_physical_device_surface_capabilities(gpu.physical_device, gpu.surface) }.map_err(check("vkGetPhysicalDeviceSurfaceCapabilitiesKHR"))?;
        let extent = if caps.current_extent.width != u32::MAX {
            caps.current_extent
        } else {
            vk::Extent2D {
                width: wanted.0.clamp(caps.min_image_extent.width, caps.max_image_extent.width),
                height: wanted.1.clamp(caps.min_image_extent.height, caps.max_image_extent.height),
            }
        };
        let old = self.swapchain;
        self.destroy_images(gpu);
        self.extent = extent;
        if extent.width == 0 || extent.height == 0 {
            if old != vk::SwapchainKHR::null() {
                unsafe { self.loader.destroy_swapchain(old, None) };
            }
            self.swapchain = vk::SwapchainKHR::null();
            return Ok(());
        }
        let formats = unsafe { gpu.surface_loader.get_physical_device_surface_formats(gpu.physical_device, gpu.surface) }.map_err(check("vkGetPhysicalDeviceSurfaceFormatsKHR"))?;
        // 8-bit formats whose bytes the host writes as they are (sRGB-encoded by the tone map).
        let pick = [vk::Format::B8G8R8A8_UNORM, vk::Format::R8G8B8A8_UNORM, vk::Format::B8G8R8A8_SRGB, vk::Format::R8G8B8A8_SRGB];
        let format = pick
            .iter()
            .find_map(|f| formats.iter().find(|s| s.format == *f))
            .copied()
            .ok_or_else(|| dofray_engine::Error::NoDevice(format!("the surface offers no 8-bit RGBA/BGRA format ({formats:?})")))?;
        self.format = format.format;
        let mut count = caps.min_image_count.max(2);
        if caps.max_image_count > 0 {
            count = count.min(caps.max_image_count);
        }
        let info = vk::SwapchainCreateInfoKHR::default()
            .surface(gpu.surface)
            .min_image_count(count)
            .image_format(format.format)
            .image_color_space(format.color_space)
            .image_extent(extent)
            .image_array_layers(1)
            .image_usage(vk::ImageUsageFlags::TRANSFER_DST)
            .image_sharing_mode(vk::SharingMode::EXCLUSIVE)
            .pre_transform(if caps.supported_transforms.contains(vk::SurfaceTransformFlagsKHR::IDENTITY) { vk::SurfaceTransformFlagsKHR::IDENTITY } else { caps.current_transform })
            .composite_alpha(if caps.supported_composite_alpha.contains(vk::CompositeAlphaFlagsKHR::OPAQUE) { vk::CompositeAlphaFlagsKHR::OPAQUE } else { vk::CompositeAlphaFlagsKHR::INHERIT })
            .present_mode(vk::PresentModeKHR::FIFO)
            .clipped(true)
            .old_swapchain(old);
        if !caps.supported_usage_flags.contains(vk::ImageUsageFlags::TRANSFER_DST) {
            return Err(dofray_engine::Error::NoDevice("the surface's images cannot be transfer destinations".into()));
        }
        let created = unsafe { self.loader.create_swapchain(&info, None) };
        if old != vk::SwapchainKHR::null() {
            unsafe { self.loader.destroy_swapchain(old, None) };
        }
        self.swapchain = vk::SwapchainKHR::null();
        self.swapchain = created.map_err(check("vkCreateSwapchainKHR"))?;
        self.images = unsafe { self.loader.get_swapchain_images(self.swapchain) }.map_err(check("vkGetSwapchainImagesKHR"))?;
        for _ in &self.images {
            self.copied.push(unsafe { d.create_semaphore(&vk::SemaphoreCreateInfo::default(), None) }.map_err(check("vkCreateSemaphore"))?);
        }
        // The staging buffer: one 4-byte texel a pixel, host-visible and coherent.
        let size = extent.width as u64 * extent.height as u64 * 4;
        let buffer = unsafe { d.create_buffer(&vk::BufferCreateInfo::default().size(size).usage(vk::BufferUsageFlags::TRANSFER_SRC), None) }.map_err(check("vkCreateBuffer"))?;
        self.staging = buffer;
        let req = unsafe { d.get_buffer_memory_requirements(buffer) };
        let mem_props = unsafe { gpu.instance.get_physical_device_memory_properties(gpu.physical_device) };
        let wanted_flags = vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT;
        let type_index = (0..mem_props.memory_type_count)
            .find(|&i| req.memory_type_bits & (1 << i) != 0 && mem_props.memory_types[i as usize].property_flags.contains(wanted_flags))
            .ok_or_else(|| dofray_engine::Error::NoDevice("no host-visible coherent memory for the present buffer".into()))?;
        let memory = unsafe { d.allocate_memory(&vk::MemoryAllocateInfo::default().allocation_size(req.size).memory_type_index(type_index), None) }.map_err(check("vkAllocateMemory"))?;
        self.staging_memory = memory;
        unsafe { d.bind_buffer_memory(buffer, memory, 0) }.map_err(check("vkBindBufferMemory"))?;
        self.staging_ptr = unsafe { d.map_memory(memory, 0, size, vk::MemoryMapFlags::empty()) }.map_err(check("vkMapMemory"))? as *mut u8;
        self.staging_size = size;
        Ok(())
    }

    fn destroy_images(&mut self, gpu: &Gpu) {
        let d = &gpu.device;
        unsafe {
            for s in self.copied.drain(..) {
                d.destroy_semaphore(s, None);
            }
            if self.staging != vk::Buffer::null() {
                d.destroy_buffer(self.staging, None);
                d.free_memory(self.staging_memory, None);
            }
        }
        self.images.clear();
        self.staging = vk::Buffer::null();
        self.staging_memory = vk::DeviceMemory::null();
        self.staging_ptr = std::ptr::null_mut();
        self.staging_size = 0;
    }

    /// Shows `rgb` (8-bit sRGB, `extent` pixels, row-major): acquire, copy, present.
    pub fn present(&mut self, gpu: &Gpu, rgb: &[u8], wanted: (u32, u32)) -> R<Presented> {
        if self.swapchain == vk::SwapchainKHR::null() {
            self.recreate(gpu, wanted)?;
            return Ok(if self.swapchain == vk::SwapchainKHR::null() { Presented::Hidden } else { Presented::Recreated });
        }
        let d = &gpu.device;
        unsafe { d.wait_for_fences(&[self.fence], true, u64::MAX) }.map_err(check("vkWaitForFences"))?;
        let index = match unsafe { self.loader.acquire_next_image(self.swapchain, u64::MAX, self.acquired, vk::Fence::null()) } {
            Ok((i, _suboptimal)) => i,
            Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => {
                self.recreate(gpu, wanted)?;
                return Ok(Presented::Recreated);
            }
            Err(e) => return Err(check("vkAcquireNextImageKHR")(e)),
        };
        unsafe { d.reset_fences(&[self.fence]) }.map_err(check("vkResetFences"))?;
        // The texels, in the swapchain format's byte order.
        let n = (self.extent.width * self.extent.height) as usize;
        let out = unsafe { std::slice::from_raw_parts_mut(self.staging_ptr, n * 4) };
        let bgr = matches!(self.format, vk::Format::B8G8R8A8_UNORM | vk::Format::B8G8R8A8_SRGB);
        for (o, p) in out.chunks_exact_mut(4).zip(rgb.chunks_exact(3)) {
            if bgr {
                o.copy_from_slice(&[p[2], p[1], p[0], 255]);
            } else {
                o.copy_from_slice(&[p[0], p[1], p[2], 255]);
            }
        }
        let image = self.images[index as usize];
        let range = vk::ImageSubresourceRange::default().aspect_mask(vk::ImageAspectFlags::COLOR).level_count(1).layer_count(1);
        unsafe {
            d.reset_command_buffer(self.cmd, vk::CommandBufferResetFlags::empty()).map_err(check("vkResetCommandBuffer"))?;
            d.begin_command_buffer(self.cmd, &vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT)).map_err(check("vkBeginCommandBuffer"))?;
            let to_dst = vk::ImageMemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::empty())
                .dst_access_mask(vk::AccessFlags::TRANSFER_WRITE)
                .old_layout(vk::ImageLayout::UNDEFINED)
                .new_layout(vk::ImageLayout::TRANSFER_DST_OPTIMAL)
                .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .image(image)
                .subresource_range(range);
            d.cmd_pipeline_barrier(self.cmd, vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::TRANSFER, vk::DependencyFlags::empty(), &[], &[], &[to_dst]);
            let region = vk::BufferImageCopy::default()
                .image_subresource(vk::ImageSubresourceLayers::default().aspect_mask(vk::ImageAspectFlags::COLOR).layer_count(1))
                .image_extent(vk::Extent3D { width: self.extent.width, height: self.extent.height, depth: 1 });
            d.cmd_copy_buffer_to_image(self.cmd, self.staging, image, vk::ImageLayout::TRANSFER_DST_OPTIMAL, &[region]);
            let to_present = vk::ImageMemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
                .dst_access_mask(vk::AccessFlags::empty())
                .old_layout(vk::ImageLayout::TRANSFER_DST_OPTIMAL)
                .new_layout(vk::ImageLayout::PRESENT_SRC_KHR)
                .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .image(image)
                .subresource_range(range);
            d.cmd_pipeline_barrier(self.cmd, vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::BOTTOM_OF_PIPE, vk::DependencyFlags::empty(), &[], &[], &[to_present]);
            d.end_command_buffer(self.cmd).map_err(check("vkEndCommandBuffer"))?;
            let waits = [self.acquired];
            let stages = [vk::PipelineStageFlags::TRANSFER];
            let signals = [self.copied[index as usize]];
            let cmds = [self.cmd];
            let submit = vk::SubmitInfo::default().wait_semaphores(&waits).wait_dst_stage_mask(&stages).command_buffers(&cmds).signal_semaphores(&signals);
            d.queue_submit(gpu.queue, &[submit], self.fence).map_err(check("vkQueueSubmit"))?;
            let swapchains = [self.swapchain];
            let indices = [index];
            let info = vk::PresentInfoKHR::default().wait_semaphores(&signals).swapchains(&swapchains).image_indices(&indices);
            match self.loader.queue_present(gpu.queue, &info) {
                Ok(false) => Ok(Presented::Shown),
                Ok(true) | Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => {
                    self.recreate(gpu, wanted)?;
                    Ok(Presented::Shown)
                }
                Err(e) => Err(check("vkQueuePresentKHR")(e)),
            }
        }
    }

    pub fn destroy(&mut self, gpu: &Gpu) {
        let d = &gpu.device;
        unsafe {
            let _ = d.device_wait_idle();
        }
        self.destroy_images(gpu);
        unsafe {
            if self.swapchain != vk::SwapchainKHR::null() {
                self.loader.destroy_swapchain(self.swapchain, None);
            }
            self.swapchain = vk::SwapchainKHR::null();
            d.destroy_semaphore(self.acquired, None);
            d.destroy_fence(self.fence, None);
            d.destroy_command_pool(self.pool, None);
        }
    }
}
