//! The compute path of the present pass: `present.comp` (compiled at start-up with the engine's
//! glslang options) writes the tone-mapped image and the readout straight into the swapchain
//! image, bound as a storage image. Used where the surface's images allow storage use and the
//! format can be a storage image written without a format qualifier; `swapchain` falls back to
//! the copy path otherwise. Place: recorded by `Swapchain::present` between acquire and present.

use ash::vk;

use super::gpu::Gpu;
use super::host_buffer::HostBuffer;

const SOURCE: &str = include_str!("present.comp");

type R<T> = Result<T, dofray_engine::Error>;

fn check(call: &'static str) -> impl Fn(vk::Result) -> dofray_engine::Error {
    move |result| dofray_engine::Error::Vulkan { call, result }
}

/// Whether the surface's images in `format` can be written by the compute path.
pub fn supported(gpu: &Gpu, caps: &vk::SurfaceCapabilitiesKHR, format: vk::Format) -> bool {
    let props = unsafe { gpu.instance.get_physical_device_format_properties(gpu.physical_device, format) };
    gpu.storage_without_format
        && caps.supported_usage_flags.contains(vk::ImageUsageFlags::STORAGE)
        && props.optimal_tiling_features.contains(vk::FormatFeatureFlags::STORAGE_IMAGE)
}

pub fn compile() -> Result<Vec<u32>, String> {
    dofray_engine::vk::glsl_compiler::compile_compute("view/present.comp", SOURCE, &|_| None, true)
}

pub struct ComputePresent {
    module: vk::ShaderModule,
    set_layout: vk::DescriptorSetLayout,
    layout: vk::PipelineLayout,
    pipeline: vk::Pipeline,
    pool: vk::DescriptorPool,
    sets: Vec<vk::DescriptorSet>,
    views: Vec<vk::ImageView>,
    pub linear: Option<HostBuffer>,
    pub mask: Option<HostBuffer>,
}

impl ComputePresent {
    pub fn new(gpu: &Gpu) -> R<ComputePresent> {
        let d = &gpu.device;
        let words = compile().map_err(|e| dofray_engine::Error::Settings(format!("view/present.comp: {e}")))?;
        let module = unsafe { d.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&words), None) }.map_err(check("vkCreateShaderModule"))?;
        let bindings = [
            vk::DescriptorSetLayoutBinding::default().binding(0).descriptor_type(vk::DescriptorType::STORAGE_IMAGE).descriptor_count(1).stage_flags(vk::ShaderStageFlags::COMPUTE),
            vk::DescriptorSetLayoutBinding::default().binding(1).descriptor_type(vk::DescriptorType::STORAGE_BUFFER).descriptor_count(1).stage_flags(vk::ShaderStageFlags::COMPUTE),
            vk::DescriptorSetLayoutBinding::default().binding(2).descriptor_type(vk::DescriptorType::STORAGE_BUFFER).descriptor_count(1).stage_flags(vk::ShaderStageFlags::COMPUTE),
        ];
        let set_layout = unsafe { d.create_descriptor_set_layout(&vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings), None) }.map_err(check("vkCreateDescriptorSetLayout"))?;
        let ranges = [vk::PushConstantRange::default().stage_flags(vk::ShaderStageFlags::COMPUTE).size(8)];
        let set_layouts = [set_layout];
        let layout = unsafe { d.create_pipeline_layout(&vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts).push_constant_ranges(&ranges), None) }.map_err(check("vkCreatePipelineLayout"))?;
        let stage = vk::PipelineShaderStageCreateInfo::default().stage(vk::ShaderStageFlags::COMPUTE).module(module).name(c"main");
        let info = [vk::ComputePipelineCreateInfo::default().stage(stage).layout(layout)];
        let pipeline = unsafe { d.create_compute_pipelines(vk::PipelineCache::null(), &info, None) }.map_err(|(_, e)| check("vkCreateComputePipelines")(e))?[0];
        Ok(ComputePresent { module, set_layout, layout, pipeline, pool: vk::DescriptorPool::null(), sets: Vec::new(), views: Vec::new(), linear: None, mask: None })
    }

    /// Views, descriptor sets and input buffers for a new swapchain's images.
    pub fn bind_images(&mut self, gpu: &Gpu, images: &[vk::Image], format: vk::Format, extent: vk::Extent2D) -> R<()> {
        self.release_images(gpu);
        let d = &gpu.device;
        let pixels = extent.width as u64 * extent.height as u64;
        self.linear = Some(HostBuffer::new(&gpu.instance, gpu.physical_device, d, pixels * 12, vk::BufferUsageFlags::STORAGE_BUFFER)?);
        self.mask = Some(HostBuffer::new(&gpu.instance, gpu.physical_device, d, pixels.div_ceil(4) * 4, vk::BufferUsageFlags::STORAGE_BUFFER)?);
        let n = images.len() as u32;
        let sizes = [
            vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_IMAGE, descriptor_count: n },
            vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_BUFFER, descriptor_count: 2 * n },
        ];
        self.pool = unsafe { d.create_descriptor_pool(&vk::DescriptorPoolCreateInfo::default().max_sets(n).pool_sizes(&sizes), None) }.map_err(check("vkCreateDescriptorPool"))?;
        let layouts = vec![self.set_layout; images.len()];
        self.sets = unsafe { d.allocate_descriptor_sets(&vk::DescriptorSetAllocateInfo::default().descriptor_pool(self.pool).set_layouts(&layouts)) }.map_err(check("vkAllocateDescriptorSets"))?;
        let range = vk::ImageSubresourceRange::default().aspect_mask(vk::ImageAspectFlags::COLOR).level_count(1).layer_count(1);
        for (i, &image) in images.iter().enumerate() {
            let view = unsafe { d.create_image_view(&vk::ImageViewCreateInfo::default().image(image).view_type(vk::ImageViewType::TYPE_2D).format(format).subresource_range(range), None) }
                .map_err(check("vkCreateImageView"))?;
            self.views.push(view);
            let image_info = [vk::DescriptorImageInfo::default().image_view(view).image_layout(vk::ImageLayout::GENERAL)];
            let linear = [vk::DescriptorBufferInfo::default().buffer(self.linear.as_ref().expect("made above").buffer).range(vk::WHOLE_SIZE)];
            let mask = [vk::DescriptorBufferInfo::default().buffer(self.mask.as_ref().expect("made above").buffer).range(vk::WHOLE_SIZE)];
            let writes = [
                vk::WriteDescriptorSet::default().dst_set(self.sets[i]).dst_binding(0).descriptor_type(vk::DescriptorType::STORAGE_IMAGE).image_info(&image_info),
                vk::WriteDescriptorSet::default().dst_set(self.sets[i]).dst_binding(1).descriptor_type(vk::DescriptorType::STORAGE_BUFFER).buffer_info(&linear),
                vk::WriteDescriptorSet::default().dst_set(self.sets[i]).dst_binding(2).descriptor_type(vk::DescriptorType::STORAGE_BUFFER).buffer_info(&mask),
            ];
            unsafe { d.update_descriptor_sets(&writes, &[]) };
        }
        Ok(())
    }

    /// Fills the input buffers: linear RGB and the readout mask, both at the swapchain's extent.
    pub fn upload(&mut self, linear: &[f32], mask: &[u8]) {
        if let Some(b) = self.linear.as_mut() {
            let bytes: &[u8] = bytemuck_cast(linear);
            let n = bytes.len().min(b.size as usize);
            b.bytes()[..n].copy_from_slice(&bytes[..n]);
        }
        if let Some(b) = self.mask.as_mut() {
            let n = mask.len().min(b.size as usize);
            b.bytes()[..n].copy_from_slice(&mask[..n]);
        }
    }

    /// Records the pass into swapchain image `index` (left in GENERAL layout).
    pub fn record(&self, d: &ash::Device, cmd: vk::CommandBuffer, image: vk::Image, index: usize, extent: vk::Extent2D) {
        let range = vk::ImageSubresourceRange::default().aspect_mask(vk::ImageAspectFlags::COLOR).level_count(1).layer_count(1);
        let to_general = vk::ImageMemoryBarrier::default()
            .dst_access_mask(vk::AccessFlags::SHADER_WRITE)
            .old_layout(vk::ImageLayout::UNDEFINED)
            .new_layout(vk::ImageLayout::GENERAL)
            .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .image(image)
            .subresource_range(range);
        let host = vk::MemoryBarrier::default().src_access_mask(vk::AccessFlags::HOST_WRITE).dst_access_mask(vk::AccessFlags::SHADER_READ);
        unsafe {
            d.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::HOST | vk::PipelineStageFlags::COMPUTE_SHADER, vk::PipelineStageFlags::COMPUTE_SHADER, vk::DependencyFlags::empty(), &[host], &[], &[to_general]);
            d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, self.pipeline);
            d.cmd_bind_descriptor_sets(cmd, vk::PipelineBindPoint::COMPUTE, self.layout, 0, &[self.sets[index]], &[]);
            let params = [extent.width, extent.height];
            let bytes: Vec<u8> = params.iter().flat_map(|w| w.to_le_bytes()).collect();
            d.cmd_push_constants(cmd, self.layout, vk::ShaderStageFlags::COMPUTE, 0, &bytes);
            d.cmd_dispatch(cmd, extent.width.div_ceil(8), extent.height.div_ceil(8), 1);
        }
    }

    /// Views, sets and buffers of the current images: before their swapchain goes.
    pub fn release_images(&mut self, gpu: &Gpu) {
        let d = &gpu.device;
        unsafe {
            for v in self.views.drain(..) {
                d.destroy_image_view(v, None);
            }
            if self.pool != vk::DescriptorPool::null() {
                d.destroy_descriptor_pool(self.pool, None);
            }
        }
        self.pool = vk::DescriptorPool::null();
        self.sets.clear();
        if let Some(b) = self.linear.take() {
            b.destroy(d);
        }
        if let Some(b) = self.mask.take() {
            b.destroy(d);
        }
    }

    pub fn destroy(&mut self, gpu: &Gpu) {
        self.release_images(gpu);
        let d = &gpu.device;
        unsafe {
            d.destroy_pipeline(self.pipeline, None);
            d.destroy_pipeline_layout(self.layout, None);
            d.destroy_descriptor_set_layout(self.set_layout, None);
            d.destroy_shader_module(self.module, None);
        }
    }
}

fn bytemuck_cast(v: &[f32]) -> &[u8] {
    unsafe { std::slice::from_raw_parts(v.as_ptr() as *const u8, std::mem::size_of_val(v)) }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_present_shader_compiles() {
        super::compile().unwrap();
    }
}
