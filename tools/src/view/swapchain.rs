//! The present pass: the swapchain of the window's surface, and each frame's tone-mapped image
//! with its readout written into the acquired swapchain image, which is then presented. Two
//! paths: compute (`present_compute`: the shader tone-maps into the image as a storage image)
//! where the surface allows storage use, else copy (the host tone-maps, `compose::rgb8`, and the
//! bytes are copied from a host-visible buffer). A capture copies the presented image back for
//! screenshots. Place: after the batch of lens samples, once a frame. Handles out-of-date and
//! suboptimal swapchains (recreated at the surface's current extent) and zero extents (a
//! minimized window: nothing is presented).

use ash::vk;

use super::compose::Composed;
use super::gpu::Gpu;
use super::host_buffer::HostBuffer;
use super::present_compute::{self, ComputePresent};

/// Which path `--present` asks for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Path {
    Auto,
    Copy,
    Compute,
}

impl std::str::FromStr for Path {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(Path::Auto),
            "copy" => Ok(Path::Copy),
            "compute" => Ok(Path::Compute),
            _ => Err(format!("present path {s:?} must be auto, copy or compute")),
        }
    }
}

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
    /// The copy path's texels.
    staging: Option<HostBuffer>,
    /// Where a capture lands (surfaces whose images can be transfer sources).
    readback: Option<HostBuffer>,
    wanted_path: Path,
    /// The compute path, where this swapchain's images allow it.
    compute: Option<ComputePresent>,
    pub uses_compute: bool,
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
    pub fn new(gpu: &Gpu, wanted: (u32, u32), path: Path) -> R<Swapchain> {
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
            staging: None,
            readback: None,
            wanted_path: path,
            compute: None,
            uses_compute: false,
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
        let compute = self.wanted_path != Path::Copy && present_compute::supported(gpu, &caps, format.format);
        if self.wanted_path == Path::Compute && !compute {
            return Err(dofray_engine::Error::NoDevice(format!("--present compute: the surface's {:?} images cannot be storage images here", format.format)));
        }
        if !compute && !caps.supported_usage_flags.contains(vk::ImageUsageFlags::TRANSFER_DST) {
            return Err(dofray_engine::Error::NoDevice("the surface's images can be neither storage images nor transfer destinations".into()));
        }
        let capture = caps.supported_usage_flags.contains(vk::ImageUsageFlags::TRANSFER_SRC);
        let mut usage = if compute { vk::ImageUsageFlags::STORAGE } else { vk::ImageUsageFlags::TRANSFER_DST };
        if capture {
            usage |= vk::ImageUsageFlags::TRANSFER_SRC;
        }
        let info = info.image_usage(usage);
        if compute != self.uses_compute || old == vk::SwapchainKHR::null() {
            println!("present: {}", if compute { "compute (storage image)" } else { "copy (from a host buffer)" });
        }
        self.uses_compute = compute;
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
        // One 4-byte texel a pixel, host-visible and coherent.
        let size = extent.width as u64 * extent.height as u64 * 4;
        if compute {
            if self.compute.is_none() {
                self.compute = Some(ComputePresent::new(gpu)?);
            }
            self.compute.as_mut().expect("made above").bind_images(gpu, &self.images, format.format, extent)?;
        } else {
            self.staging = Some(HostBuffer::new(&gpu.instance, gpu.physical_device, d, size, vk::BufferUsageFlags::TRANSFER_SRC)?);
        }
        if capture {
            self.readback = Some(HostBuffer::new(&gpu.instance, gpu.physical_device, d, size, vk::BufferUsageFlags::TRANSFER_DST)?);
        }
        Ok(())
    }

    fn destroy_images(&mut self, gpu: &Gpu) {
        let d = &gpu.device;
        unsafe {
            for s in self.copied.drain(..) {
                d.destroy_semaphore(s, None);
            }
        }
        if let Some(c) = self.compute.as_mut() {
            c.release_images(gpu);
        }
        if let Some(b) = self.staging.take() {
            b.destroy(d);
        }
        if let Some(b) = self.readback.take() {
            b.destroy(d);
        }
        self.images.clear();
    }

    /// Shows `frame` (at this swapchain's extent): acquire, the compute pass or the copy,
    /// present. With `capture`, also returns the presented pixels (8-bit RGB) where the surface
    /// lets its images be copied from (`None` otherwise).
    pub fn present(&mut self, gpu: &Gpu, frame: &Composed, wanted: (u32, u32), capture: bool) -> R<(Presented, Option<Vec<u8>>)> {
        if self.swapchain == vk::SwapchainKHR::null() {
            self.recreate(gpu, wanted)?;
            return Ok((if self.swapchain == vk::SwapchainKHR::null() { Presented::Hidden } else { Presented::Recreated }, None));
        }
        if (frame.width, frame.height) != (self.extent.width, self.extent.height) {
            return Ok((Presented::Recreated, None));
        }
        let d = &gpu.device;
        unsafe { d.wait_for_fences(&[self.fence], true, u64::MAX) }.map_err(check("vkWaitForFences"))?;
        let index = match unsafe { self.loader.acquire_next_image(self.swapchain, u64::MAX, self.acquired, vk::Fence::null()) } {
            Ok((i, _suboptimal)) => i,
            Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => {
                self.recreate(gpu, wanted)?;
                return Ok((Presented::Recreated, None));
            }
            Err(e) => return Err(check("vkAcquireNextImageKHR")(e)),
        };
        unsafe { d.reset_fences(&[self.fence]) }.map_err(check("vkResetFences"))?;
        let bgr = matches!(self.format, vk::Format::B8G8R8A8_UNORM | vk::Format::B8G8R8A8_SRGB);
        let image = self.images[index as usize];
        let range = vk::ImageSubresourceRange::default().aspect_mask(vk::ImageAspectFlags::COLOR).level_count(1).layer_count(1);
        let barrier = |src: vk::AccessFlags, dst: vk::AccessFlags, old: vk::ImageLayout, new: vk::ImageLayout| {
            vk::ImageMemoryBarrier::default()
                .src_access_mask(src)
                .dst_access_mask(dst)
                .old_layout(old)
                .new_layout(new)
                .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
                .image(image)
                .subresource_range(range)
        };
        let capture = capture && self.readback.is_some();
        unsafe {
            d.reset_command_buffer(self.cmd, vk::CommandBufferResetFlags::empty()).map_err(check("vkResetCommandBuffer"))?;
            d.begin_command_buffer(self.cmd, &vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT)).map_err(check("vkBeginCommandBuffer"))?;
            // The image written, in `layout`, by `stage` with `access`.
            let (layout, stage, access) = if let Some(c) = self.compute.as_mut().filter(|_| self.uses_compute) {
                c.upload(&frame.linear, &frame.mask);
                c.record(d, self.cmd, image, index as usize, self.extent);
                (vk::ImageLayout::GENERAL, vk::PipelineStageFlags::COMPUTE_SHADER, vk::AccessFlags::SHADER_WRITE)
            } else {
                let staging = self.staging.as_mut().expect("the copy path has its buffer");
                let out = staging.bytes();
                for (o, p) in out.chunks_exact_mut(4).zip(frame.rgb8().chunks_exact(3)) {
                    o.copy_from_slice(&if bgr { [p[2], p[1], p[0], 255] } else { [p[0], p[1], p[2], 255] });
                }
                let to_dst = barrier(vk::AccessFlags::empty(), vk::AccessFlags::TRANSFER_WRITE, vk::ImageLayout::UNDEFINED, vk::ImageLayout::TRANSFER_DST_OPTIMAL);
                d.cmd_pipeline_barrier(self.cmd, vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::TRANSFER, vk::DependencyFlags::empty(), &[], &[], &[to_dst]);
                let region = vk::BufferImageCopy::default()
                    .image_subresource(vk::ImageSubresourceLayers::default().aspect_mask(vk::ImageAspectFlags::COLOR).layer_count(1))
                    .image_extent(vk::Extent3D { width: self.extent.width, height: self.extent.height, depth: 1 });
                d.cmd_copy_buffer_to_image(self.cmd, staging.buffer, image, vk::ImageLayout::TRANSFER_DST_OPTIMAL, &[region]);
                (vk::ImageLayout::TRANSFER_DST_OPTIMAL, vk::PipelineStageFlags::TRANSFER, vk::AccessFlags::TRANSFER_WRITE)
            };
            let (layout, stage, access) = if capture {
                let to_src = barrier(access, vk::AccessFlags::TRANSFER_READ, layout, vk::ImageLayout::TRANSFER_SRC_OPTIMAL);
                d.cmd_pipeline_barrier(self.cmd, stage, vk::PipelineStageFlags::TRANSFER, vk::DependencyFlags::empty(), &[], &[], &[to_src]);
                let region = vk::BufferImageCopy::default()
                    .image_subresource(vk::ImageSubresourceLayers::default().aspect_mask(vk::ImageAspectFlags::COLOR).layer_count(1))
                    .image_extent(vk::Extent3D { width: self.extent.width, height: self.extent.height, depth: 1 });
                let readback = self.readback.as_ref().expect("checked").buffer;
                d.cmd_copy_image_to_buffer(self.cmd, image, vk::ImageLayout::TRANSFER_SRC_OPTIMAL, readback, &[region]);
                let to_host = vk::MemoryBarrier::default().src_access_mask(vk::AccessFlags::TRANSFER_WRITE).dst_access_mask(vk::AccessFlags::HOST_READ);
                d.cmd_pipeline_barrier(self.cmd, vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::HOST, vk::DependencyFlags::empty(), &[to_host], &[], &[]);
                (vk::ImageLayout::TRANSFER_SRC_OPTIMAL, vk::PipelineStageFlags::TRANSFER, vk::AccessFlags::TRANSFER_READ)
            } else {
                (layout, stage, access)
            };
            let to_present = barrier(access, vk::AccessFlags::empty(), layout, vk::ImageLayout::PRESENT_SRC_KHR);
            d.cmd_pipeline_barrier(self.cmd, stage, vk::PipelineStageFlags::BOTTOM_OF_PIPE, vk::DependencyFlags::empty(), &[], &[], &[to_present]);
            d.end_command_buffer(self.cmd).map_err(check("vkEndCommandBuffer"))?;
            let waits = [self.acquired];
            let stages = [if self.uses_compute { vk::PipelineStageFlags::COMPUTE_SHADER } else { vk::PipelineStageFlags::TRANSFER }];
            let signals = [self.copied[index as usize]];
            let cmds = [self.cmd];
            let submit = vk::SubmitInfo::default().wait_semaphores(&waits).wait_dst_stage_mask(&stages).command_buffers(&cmds).signal_semaphores(&signals);
            d.queue_submit(gpu.queue, &[submit], self.fence).map_err(check("vkQueueSubmit"))?;
            let captured = if capture {
                d.wait_for_fences(&[self.fence], true, u64::MAX).map_err(check("vkWaitForFences"))?;
                let texels = self.readback.as_mut().expect("checked").bytes();
                let n = (self.extent.width * self.extent.height) as usize;
                Some(texels[..n * 4].chunks_exact(4).flat_map(|t| if bgr { [t[2], t[1], t[0]] } else { [t[0], t[1], t[2]] }).collect())
            } else {
                None
            };
            let swapchains = [self.swapchain];
            let indices = [index];
            let info = vk::PresentInfoKHR::default().wait_semaphores(&signals).swapchains(&swapchains).image_indices(&indices);
            match self.loader.queue_present(gpu.queue, &info) {
                Ok(false) => Ok((Presented::Shown, captured)),
                Ok(true) | Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => {
                    self.recreate(gpu, wanted)?;
                    Ok((Presented::Shown, captured))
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
        if let Some(mut c) = self.compute.take() {
            c.destroy(gpu);
        }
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
