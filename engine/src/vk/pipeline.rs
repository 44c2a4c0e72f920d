//! Compute pipelines and their descriptor sets.
//!
//! Every pass declares its bindings in Rust (set 0 is the scene, `gpu_scene::SCENE_BINDINGS`;
//! set 1 the pass's own buffers) and the size of its push constants; `dispatch` checks the
//! constants' size against that declaration, so a host struct out of step with its shader is an
//! error at the call, not a silent misread.

use ash::vk;

use crate::error::{Error, Result, VkContext};
use crate::vk::{shaders, Context};

/// One binding of a descriptor set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Binding {
    Storage,
    Uniform,
}

impl Binding {
    fn ty(self) -> vk::DescriptorType {
        match self {
            Binding::Storage => vk::DescriptorType::STORAGE_BUFFER,
            Binding::Uniform => vk::DescriptorType::UNIFORM_BUFFER,
        }
    }
}

/// What a pass needs: its shader, its sets' bindings and its push-constant size.
pub struct PipelineDesc<'a> {
    /// The pass's name: its shader is `glsl/<name>.comp`; the name is also its debug label and
    /// its row in the timing report.
    pub name: &'a str,
    pub sets: &'a [&'a [Binding]],
    pub push_constant_bytes: u32,
    /// The shader's `local_size_x/y/z`, to turn invocation counts into workgroup counts.
    pub local_size: [u32; 3],
}

pub struct ComputePipeline {
    pub name: String,
    pub pipeline: vk::Pipeline,
    pub layout: vk::PipelineLayout,
    pub set_layouts: Vec<vk::DescriptorSetLayout>,
    pub sets: Vec<Vec<Binding>>,
    pub push_constant_bytes: u32,
    pub local_size: [u32; 3],
}

impl ComputePipeline {
    pub fn new(ctx: &Context, desc: &PipelineDesc) -> Result<Self> {
        Self::new_specialized(ctx, desc, &[])
    }

    /// A pipeline with specialization constants `constants[i]` for `constant_id = i` (32 bits
    /// each; a bool is 0 or 1).
    pub fn new_specialized(ctx: &Context, desc: &PipelineDesc, constants: &[u32]) -> Result<Self> {
        let code = shaders::spirv(&format!("{}.comp", desc.name))?;
        Self::build(ctx, desc, &code, constants)
    }

    pub fn from_spirv(ctx: &Context, desc: &PipelineDesc, code: &[u32]) -> Result<Self> {
        Self::build(ctx, desc, code, &[])
    }

    fn build(ctx: &Context, desc: &PipelineDesc, code: &[u32], constants: &[u32]) -> Result<Self> {
        let d = &ctx.device;
        let mut set_layouts = Vec::new();
        let cleanup = |set_layouts: &[vk::DescriptorSetLayout]| unsafe {
            for &l in set_layouts {
                d.destroy_descriptor_set_layout(l, None);
            }
        };
        for bindings in desc.sets {
            let b: Vec<vk::DescriptorSetLayoutBinding> = bindings
                .iter()
                .enumerate()
                .map(|(i, b)| {
                    vk::DescriptorSetLayoutBinding::default()
                        .binding(i as u32)
                        .descriptor_type(b.ty())
                        .descriptor_count(1)
                        .stage_flags(vk::ShaderStageFlags::COMPUTE)
                })
                .collect();
            match unsafe { d.create_descriptor_set_layout(&vk::DescriptorSetLayoutCreateInfo::default().bindings(&b), None) } {
                Ok(l) => set_layouts.push(l),
                Err(e) => {
                    cleanup(&set_layouts);
                    return Err(Error::Vulkan { call: "vkCreateDescriptorSetLayout", result: e });
                }
            }
        }
        let ranges = [vk::PushConstantRange { stage_flags: vk::ShaderStageFlags::COMPUTE, offset: 0, size: desc.push_constant_bytes }];
        let mut layout_info = vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts);
        if desc.push_constant_bytes > 0 {
            layout_info = layout_info.push_constant_ranges(&ranges);
        }
        let layout = match unsafe { d.create_pipeline_layout(&layout_info, None) } {
            Ok(l) => l,
            Err(e) => {
                cleanup(&set_layouts);
                return Err(Error::Vulkan { call: "vkCreatePipelineLayout", result: e });
            }
        };
        let module = match unsafe { d.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(code), None) } {
            Ok(m) => m,
            Err(e) => {
                unsafe { d.destroy_pipeline_layout(layout, None) };
                cleanup(&set_layouts);
                return Err(Error::Vulkan { call: "vkCreateShaderModule", result: e });
            }
        };
        let entries: Vec<vk::SpecializationMapEntry> =
            (0..constants.len() as u32).map(|i| vk::SpecializationMapEntry { constant_id: i, offset: 4 * i, size: 4 }).collect();
        let data: &[u8] = bytemuck::cast_slice(constants);
        let specialization = vk::SpecializationInfo::default().map_entries(&entries).data(data);
        let mut stage = vk::PipelineShaderStageCreateInfo::default().stage(vk::ShaderStageFlags::COMPUTE).module(module).name(c"main");
        if !constants.is_empty() {
            stage = stage.specialization_info(&specialization);
        }
        let info = [vk::ComputePipelineCreateInfo::default().stage(stage).layout(layout)];
        let pipeline = unsafe { d.create_compute_pipelines(vk::PipelineCache::null(), &info, None) };
        unsafe { d.destroy_shader_module(module, None) };
        let pipeline = match pipeline {
            Ok(p) => p[0],
            Err((_, e)) => {
                unsafe { d.destroy_pipeline_layout(layout, None) };
                cleanup(&set_layouts);
                return Err(Error::Vulkan { call: "vkCreateComputePipelines", result: e });
            }
        };
        ctx.set_name(pipeline, desc.name);
        Ok(ComputePipeline {
            name: desc.name.to_string(),
            pipeline,
            layout,
            set_layouts,
            sets: desc.sets.iter().map(|s| s.to_vec()).collect(),
            push_constant_bytes: desc.push_constant_bytes,
            local_size: desc.local_size,
        })
    }

    /// Workgroups needed to cover `invocations` threads in each dimension.
    pub fn groups_for(&self, invocations: [u32; 3]) -> [u32; 3] {
        [0, 1, 2].map(|i| invocations[i].div_ceil(self.local_size[i]).max(1))
    }

    pub fn destroy(&mut self, ctx: &Context) {
        unsafe {
            ctx.device.destroy_pipeline(self.pipeline, None);
            ctx.device.destroy_pipeline_layout(self.layout, None);
            for &l in &self.set_layouts {
                ctx.device.destroy_descriptor_set_layout(l, None);
            }
        }
        self.set_layouts.clear();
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

    pub fn destroy(&mut self, ctx: &Context) {
        for (_, p) in &mut self.built {
            p.destroy(ctx);
        }
        self.built.clear();
    }
}

/// A pool from which each frame allocates its descriptor sets; reset as a whole between frames.
pub struct DescriptorArena {
    pool: vk::DescriptorPool,
}

impl DescriptorArena {
    pub fn new(ctx: &Context, max_sets: u32) -> Result<Self> {
        let sizes = [
            vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_BUFFER, descriptor_count: max_sets * 12 },
            vk::DescriptorPoolSize { ty: vk::DescriptorType::UNIFORM_BUFFER, descriptor_count: max_sets * 2 },
        ];
        let info = vk::DescriptorPoolCreateInfo::default().max_sets(max_sets).pool_sizes(&sizes);
        let pool = unsafe { ctx.device.create_descriptor_pool(&info, None) }.vk("vkCreateDescriptorPool")?;
        Ok(DescriptorArena { pool })
    }

    /// Allocates set `set` of `pipeline` and points its bindings at `buffers`, in binding order.
    pub fn bind(&self, ctx: &Context, pipeline: &ComputePipeline, set: usize, buffers: &[vk::DescriptorBufferInfo]) -> Result<vk::DescriptorSet> {
        let kinds = &pipeline.sets[set];
        if kinds.len() != buffers.len() {
            return Err(Error::Shader {
                file: pipeline.name.clone(),
                message: format!("set {set} declares {} bindings but {} buffers were given", kinds.len(), buffers.len()),
            });
        }
        let layouts = [pipeline.set_layouts[set]];
        let ds = unsafe { ctx.device.allocate_descriptor_sets(&vk::DescriptorSetAllocateInfo::default().descriptor_pool(self.pool).set_layouts(&layouts)) }
            .vk("vkAllocateDescriptorSets")?[0];
        let infos: Vec<[vk::DescriptorBufferInfo; 1]> = buffers.iter().map(|b| [*b]).collect();
        let writes: Vec<vk::WriteDescriptorSet> = infos
            .iter()
            .enumerate()
            .map(|(i, info)| {
                vk::WriteDescriptorSet::default().dst_set(ds).dst_binding(i as u32).descriptor_type(kinds[i].ty()).buffer_info(info)
            })
            .collect();
        unsafe { ctx.device.update_descriptor_sets(&writes, &[]) };
        Ok(ds)
    }

    pub fn reset(&self, ctx: &Context) -> Result<()> {
        unsafe { ctx.device.reset_descriptor_pool(self.pool, vk::DescriptorPoolResetFlags::empty()) }.vk("vkResetDescriptorPool")
    }

    pub fn destroy(&mut self, ctx: &Context) {
        unsafe { ctx.device.destroy_descriptor_pool(self.pool, None) };
    }
}
