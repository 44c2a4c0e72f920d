//! Compute pipelines and their descriptor sets.
//!
//! A pass is its shader: `ComputePipeline::new::<P>(ctx, name)` builds the pipeline of
//! `glsl/<name>.comp` from the interface build.rs reflected from its SPIR-V (the sets and the
//! kinds of their bindings, the workgroup size, the push-constant size), and checks the host's
//! push-constant type `P` against that size, so that a host struct out of step with its shader
//! is an error when the pipeline is made, not a silent misread. Passes that include the same
//! headers declare the same sets, so a set bound for one binds for all of them.

use ash::vk;

use crate::error::{Error, Result, VkContext};
use crate::vk::spirv_interface::{BindingKind, Interface};
use crate::vk::{shaders, Context};

/// One binding of a descriptor set.
pub type Binding = BindingKind;

fn descriptor_type(b: Binding) -> vk::DescriptorType {
    match b {
        Binding::Storage => vk::DescriptorType::STORAGE_BUFFER,
        Binding::Uniform => vk::DescriptorType::UNIFORM_BUFFER,
        Binding::TexelBuffer { .. } => vk::DescriptorType::STORAGE_TEXEL_BUFFER,
    }
}

/// The Vulkan format of a texel buffer's view, from the SPIR-V format its shader declares.
fn texel_view_format(format: u32) -> Option<vk::Format> {
    use crate::vk::spirv_interface::*;
    Some(match format {
        TEXEL_FORMAT_R32F => vk::Format::R32_SFLOAT,
        TEXEL_FORMAT_RG32F => vk::Format::R32G32_SFLOAT,
        TEXEL_FORMAT_RGBA32F => vk::Format::R32G32B32A32_SFLOAT,
        TEXEL_FORMAT_R32UI => vk::Format::R32_UINT,
        TEXEL_FORMAT_RG32UI => vk::Format::R32G32_UINT,
        TEXEL_FORMAT_RGBA32UI => vk::Format::R32G32B32A32_UINT,
        _ => return None,
    })
}

/// The (`constant_id`, value) pairs of pass `name`'s specialization constants named in
/// `constants`, by the ids its SPIR-V declares for those names.
fn named_constant_ids(name: &str, constants: &[(&str, u32)]) -> Result<Vec<(u32, u32)>> {
    let interface = shaders::interface(&format!("{name}.comp"))?;
    constants
        .iter()
        .map(|&(constant, value)| match interface.spec_constants.iter().find(|(n, _)| n == constant) {
            Some(&(_, id)) => Ok((id, value)),
            None => Err(Error::Shader { file: format!("{name}.comp"), message: format!("no specialization constant {constant}") }),
        })
        .collect()
}

/// Constants `constants[i]` as (`constant_id` i, value) pairs.
fn numbered(constants: &[u32]) -> Vec<(u32, u32)> {
    constants.iter().enumerate().map(|(i, &v)| (i as u32, v)).collect()
}

/// A compute pipeline, its layout and set layouts: destroyed when dropped.
pub struct ComputePipeline {
    /// The pass's name (`glsl/<name>.comp`).
    pub name: String,
    /// The Vulkan pipeline.
    pub pipeline: vk::Pipeline,
    /// Its layout: the set layouts and the push-constant range.
    pub layout: vk::PipelineLayout,
    /// One layout per descriptor set the shader declares, set 0 first.
    pub set_layouts: Vec<vk::DescriptorSetLayout>,
    /// Per set, the kind of each binding (`None` where the shader declares none).
    pub sets: Vec<Vec<Option<Binding>>>,
    /// Size of the push-constant block, bytes (0 for none).
    pub push_constant_bytes: u32,
    /// The shader's workgroup size (`local_size_x/y/z`).
    pub local_size: [u32; 3],
    /// Made with VK_PIPELINE_CREATE_DISPATCH_BASE_BIT (`new_with_dispatch_base`).
    pub dispatch_base: bool,
    ctx: Context,
}

impl ComputePipeline {
    /// The pipeline of pass `name` (`glsl/<name>.comp`), whose push constants are a `P` (`()`
    /// for none).
    pub fn new<P: bytemuck::Pod>(ctx: &Context, name: &str) -> Result<Self> {
        Self::new_specialized::<P>(ctx, name, &[])
    }

    /// The same with specialization constants `constants[i]` for `constant_id = i` (32 bits
    /// each; a bool is 0 or 1).
    pub fn new_specialized<P: bytemuck::Pod>(ctx: &Context, name: &str, constants: &[u32]) -> Result<Self> {
        Self::make::<P>(ctx, name, &numbered(constants), false)
    }

    /// The same with the specialization constants named (as the shader names them) set to the
    /// values given, the others at their shader defaults; a name the shader does not declare is
    /// an error.
    pub fn new_with_named_constants<P: bytemuck::Pod>(ctx: &Context, name: &str, constants: &[(&str, u32)]) -> Result<Self> {
        Self::make::<P>(ctx, name, &named_constant_ids(name, constants)?, false)
    }

    /// `new_specialized` for a pass that may be dispatched from a nonzero workgroup
    /// (`Grid::From`: VK_PIPELINE_CREATE_DISPATCH_BASE_BIT).
    pub fn new_with_dispatch_base<P: bytemuck::Pod>(ctx: &Context, name: &str, constants: &[u32]) -> Result<Self> {
        Self::make::<P>(ctx, name, &numbered(constants), true)
    }

    fn make<P: bytemuck::Pod>(ctx: &Context, name: &str, constants: &[(u32, u32)], dispatch_base: bool) -> Result<Self> {
        let path = format!("{name}.comp");
        let interface = shaders::interface(&path)?;
        let bytes = std::mem::size_of::<P>() as u32;
        if bytes != interface.push_constant_bytes {
            return Err(Error::Shader {
                file: path,
                message: format!("the host's push constants are {bytes} bytes, the shader's block {}", interface.push_constant_bytes),
            });
        }
        let code = shaders::spirv(&path)?;
        Self::build(ctx, name, &interface, &code, constants, dispatch_base)
    }

    fn build(ctx: &Context, name: &str, interface: &Interface, code: &[u32], constants: &[(u32, u32)], dispatch_base: bool) -> Result<Self> {
        let d = &ctx.device;
        // Filled in as each object is made: on an early return, `Drop` destroys what exists
        // (destroying a null handle is a no-op).
        let mut p = ComputePipeline {
            name: name.to_string(),
            pipeline: vk::Pipeline::null(),
            layout: vk::PipelineLayout::null(),
            set_layouts: Vec::new(),
            sets: interface.sets.clone(),
            push_constant_bytes: interface.push_constant_bytes,
            local_size: interface.local_size,
            dispatch_base,
            ctx: ctx.clone(),
        };
        for bindings in &interface.sets {
            let b: Vec<vk::DescriptorSetLayoutBinding> = bindings
                .iter()
                .enumerate()
                .filter_map(|(i, b)| b.map(|b| (i, b)))
                .map(|(i, b)| {
                    vk::DescriptorSetLayoutBinding::default()
                        .binding(i as u32)
                        .descriptor_type(descriptor_type(b))
                        .descriptor_count(1)
                        .stage_flags(vk::ShaderStageFlags::COMPUTE)
                })
                .collect();
            let layout = unsafe { d.create_descriptor_set_layout(&vk::DescriptorSetLayoutCreateInfo::default().bindings(&b), None) }
                .vk("vkCreateDescriptorSetLayout")?;
            p.set_layouts.push(layout);
        }
        let ranges = [vk::PushConstantRange { stage_flags: vk::ShaderStageFlags::COMPUTE, offset: 0, size: interface.push_constant_bytes }];
        let mut layout_info = vk::PipelineLayoutCreateInfo::default().set_layouts(&p.set_layouts);
        if interface.push_constant_bytes > 0 {
            layout_info = layout_info.push_constant_ranges(&ranges);
        }
        p.layout = unsafe { d.create_pipeline_layout(&layout_info, None) }.vk("vkCreatePipelineLayout")?;
        let module = unsafe { d.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(code), None) }.vk("vkCreateShaderModule")?;
        let entries: Vec<vk::SpecializationMapEntry> =
            constants.iter().enumerate().map(|(i, &(id, _))| vk::SpecializationMapEntry { constant_id: id, offset: 4 * i as u32, size: 4 }).collect();
        let values: Vec<u32> = constants.iter().map(|&(_, v)| v).collect();
        let data: &[u8] = bytemuck::cast_slice(&values);
        let specialization = vk::SpecializationInfo::default().map_entries(&entries).data(data);
        let mut stage = vk::PipelineShaderStageCreateInfo::default().stage(vk::ShaderStageFlags::COMPUTE).module(module).name(c"main");
        if !constants.is_empty() {
            stage = stage.specialization_info(&specialization);
        }
        let flags = if dispatch_base { vk::PipelineCreateFlags::DISPATCH_BASE } else { vk::PipelineCreateFlags::empty() };
        let info = [vk::ComputePipelineCreateInfo::default().flags(flags).stage(stage).layout(p.layout)];
        let pipeline = unsafe { d.create_compute_pipelines(vk::PipelineCache::null(), &info, None) };
        unsafe { d.destroy_shader_module(module, None) };
        p.pipeline = pipeline.map_err(|(_, e)| Error::Vulkan { call: "vkCreateComputePipelines", result: e })?[0];
        ctx.set_name(p.pipeline, name);
        Ok(p)
    }

    /// Workgroups needed to cover `invocations` threads in each dimension.
    pub fn groups_for(&self, invocations: [u32; 3]) -> [u32; 3] {
        [0, 1, 2].map(|i| invocations[i].div_ceil(self.local_size[i]).max(1))
    }

}

impl Drop for ComputePipeline {
    fn drop(&mut self) {
        // After a timed-out submission the device may still run it: leaked, not destroyed.
        if self.ctx.is_abandoned() {
            return;
        }
        let d = &self.ctx.device;
        unsafe {
            d.destroy_pipeline(self.pipeline, None);
            d.destroy_pipeline_layout(self.layout, None);
            for &l in &self.set_layouts {
                d.destroy_descriptor_set_layout(l, None);
            }
        }
    }
}

/// The pipelines of one pass built for several sets of specialization constants, each built on
/// its first use: a pass whose settings choose between code paths is specialized to the path a
/// frame takes, so that its kernel carries no other (on lavapipe a kernel pays for every branch
/// compiled into it, taken or not).
pub struct PipelineVariants<K> {
    build: fn(&Context, K) -> Result<ComputePipeline>,
    built: Vec<(K, ComputePipeline)>,
}

impl<K: Copy + PartialEq> PipelineVariants<K> {
    /// Variants of the pass that `build` makes from a key, none built yet.
    pub fn new(build: fn(&Context, K) -> Result<ComputePipeline>) -> Self {
        PipelineVariants { build, built: Vec::new() }
    }

    /// Builds the pipeline of `key` unless it exists.
    pub fn ensure(&mut self, ctx: &Context, key: K) -> Result<()> {
        if !self.built.iter().any(|(k, _)| *k == key) {
            let p = (self.build)(ctx, key)?;
            self.built.push((key, p));
        }
        Ok(())
    }

    /// The pipeline of `key`, built by `ensure` before.
    pub fn get(&self, key: K) -> Option<&ComputePipeline> {
        self.built.iter().find(|(k, _)| *k == key).map(|(_, p)| p)
    }
}

/// A pool from which each frame allocates its descriptor sets; reset as a whole between frames,
/// destroyed when dropped. The views of the texel buffers its sets point at live as long as the
/// sets do.
pub struct DescriptorArena {
    pool: vk::DescriptorPool,
    views: std::cell::RefCell<Vec<vk::BufferView>>,
    ctx: Context,
}

impl DescriptorArena {
    /// A pool of `max_sets` sets (with room for 12 storage buffers, 2 uniform buffers and 8
    /// texel buffers each: the scene's set and the peeling's hold 7 texel buffers).
    pub fn new(ctx: &Context, max_sets: u32) -> Result<Self> {
        let sizes = [
            vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_BUFFER, descriptor_count: max_sets * 12 },
            vk::DescriptorPoolSize { ty: vk::DescriptorType::UNIFORM_BUFFER, descriptor_count: max_sets * 2 },
            vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_TEXEL_BUFFER, descriptor_count: max_sets * 8 },
        ];
        let info = vk::DescriptorPoolCreateInfo::default().max_sets(max_sets).pool_sizes(&sizes);
        let pool = unsafe { ctx.device.create_descriptor_pool(&info, None) }.vk("vkCreateDescriptorPool")?;
        Ok(DescriptorArena { pool, views: Default::default(), ctx: ctx.clone() })
    }

    /// A view of `info` as the texel buffer of SPIR-V format `format` that binding `binding`
    /// declares; the arena destroys it with its sets.
    fn texel_view(&self, pipeline: &ComputePipeline, binding: usize, format: u32, info: &vk::DescriptorBufferInfo) -> Result<vk::BufferView> {
        let error = |message: String| Error::Shader { file: pipeline.name.clone(), message: format!("binding {binding}: {message}") };
        let (Some(vk_format), Some(bytes)) = (texel_view_format(format), crate::vk::spirv_interface::texel_format_bytes(format)) else {
            return Err(error(format!("texel format {format} is not supported")));
        };
        let limits = &self.ctx.limits;
        if info.range == vk::WHOLE_SIZE || info.offset % limits.min_texel_buffer_offset_alignment.max(1) != 0 {
            return Err(error(format!(
                "a texel buffer needs an explicit range at an offset aligned to {} bytes",
                limits.min_texel_buffer_offset_alignment
            )));
        }
        let range = info.range - info.range % bytes as u64;
        if range / bytes as u64 > limits.max_texel_buffer_elements as u64 {
            return Err(error(format!(
                "{} texels exceed the device's maxTexelBufferElements of {}",
                range / bytes as u64,
                limits.max_texel_buffer_elements
            )));
        }
        let features = unsafe { self.ctx.instance.get_physical_device_format_properties(self.ctx.physical_device, vk_format) }.buffer_features;
        if !features.contains(vk::FormatFeatureFlags::STORAGE_TEXEL_BUFFER) {
            return Err(error(format!("the device cannot read {vk_format:?} as a storage texel buffer")));
        }
        let view_info = vk::BufferViewCreateInfo::default().buffer(info.buffer).format(vk_format).offset(info.offset).range(range.max(bytes as u64));
        let view = unsafe { self.ctx.device.create_buffer_view(&view_info, None) }.vk("vkCreateBufferView")?;
        self.views.borrow_mut().push(view);
        Ok(view)
    }

    fn destroy_views(&self) {
        for v in self.views.borrow_mut().drain(..) {
            unsafe { self.ctx.device.destroy_buffer_view(v, None) };
        }
    }

    /// Allocates set `set` of `pipeline` and points its bindings at `buffers`, in binding order.
    pub fn bind(&self, pipeline: &ComputePipeline, set: usize, buffers: &[vk::DescriptorBufferInfo]) -> Result<vk::DescriptorSet> {
        let kinds = &pipeline.sets[set];
        if kinds.len() != buffers.len() {
            return Err(Error::Shader {
                file: pipeline.name.clone(),
                message: format!("set {set} declares {} bindings but {} buffers were given", kinds.len(), buffers.len()),
            });
        }
        let d = &self.ctx.device;
        let layouts = [pipeline.set_layouts[set]];
        let ds = unsafe { d.allocate_descriptor_sets(&vk::DescriptorSetAllocateInfo::default().descriptor_pool(self.pool).set_layouts(&layouts)) }
            .vk("vkAllocateDescriptorSets")?[0];
        let infos: Vec<[vk::DescriptorBufferInfo; 1]> = buffers.iter().map(|b| [*b]).collect();
        let mut views: Vec<[vk::BufferView; 1]> = vec![[vk::BufferView::null()]; buffers.len()];
        for (i, kind) in kinds.iter().enumerate() {
            if let Some(Binding::TexelBuffer { format }) = kind {
                views[i] = [self.texel_view(pipeline, i, *format, &buffers[i])?];
            }
        }
        let writes: Vec<vk::WriteDescriptorSet> = infos
            .iter()
            .zip(&views)
            .enumerate()
            .filter_map(|(i, (info, view))| kinds[i].map(|k| (i, k, info, view)))
            .map(|(i, k, info, view)| {
                let w = vk::WriteDescriptorSet::default().dst_set(ds).dst_binding(i as u32).descriptor_type(descriptor_type(k));
                match k {
                    Binding::TexelBuffer { .. } => w.texel_buffer_view(view),
                    _ => w.buffer_info(info),
                }
            })
            .collect();
        unsafe { d.update_descriptor_sets(&writes, &[]) };
        Ok(ds)
    }

    /// Frees every set allocated from the pool, for the next frame.
    pub fn reset(&self) -> Result<()> {
        unsafe { self.ctx.device.reset_descriptor_pool(self.pool, vk::DescriptorPoolResetFlags::empty()) }.vk("vkResetDescriptorPool")?;
        self.destroy_views();
        Ok(())
    }
}

impl Drop for DescriptorArena {
    fn drop(&mut self) {
        if !self.ctx.is_abandoned() {
            unsafe { self.ctx.device.destroy_descriptor_pool(self.pool, None) };
            self.destroy_views();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn named_constants_take_the_ids_the_shader_declares() {
        assert_eq!(named_constant_ids("secondary/specular_pixels", &[("COUNT_ONLY", 1), ("POLYHEDRON_PIPELINE", 2)]).unwrap(), [(20, 1), (12, 2)]);
        // A name the shader does not declare is refused, not silently ignored.
        let e = named_constant_ids("secondary/specular_pixels", &[("COUNT_ONYL", 1)]).unwrap_err();
        assert!(e.to_string().contains("no specialization constant COUNT_ONYL"), "{e}");
        assert!(named_constant_ids("secondary/no_such_pass", &[]).is_err());
    }
}
