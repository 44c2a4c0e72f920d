//! A host-visible, coherent, persistently mapped buffer: what the present pass fills each frame
//! (the copy path's texels, the compute path's linear image and readout mask, a screenshot's
//! readback). Place: owned by `swapchain` and `present_compute`, recreated with the swapchain.

use ash::vk;

pub struct HostBuffer {
    pub buffer: vk::Buffer,
    memory: vk::DeviceMemory,
    ptr: *mut u8,
    pub size: u64,
}

impl HostBuffer {
    pub fn new(instance: &ash::Instance, pd: vk::PhysicalDevice, d: &ash::Device, size: u64, usage: vk::BufferUsageFlags) -> Result<HostBuffer, dofray_engine::Error> {
        let err = |call| move |result| dofray_engine::Error::Vulkan { call, result };
        let size = size.max(4);
        let buffer = unsafe { d.create_buffer(&vk::BufferCreateInfo::default().size(size).usage(usage), None) }.map_err(err("vkCreateBuffer"))?;
        let req = unsafe { d.get_buffer_memory_requirements(buffer) };
        let props = unsafe { instance.get_physical_device_memory_properties(pd) };
        let flags = vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT;
        let Some(type_index) = (0..props.memory_type_count).find(|&i| req.memory_type_bits & (1 << i) != 0 && props.memory_types[i as usize].property_flags.contains(flags)) else {
            unsafe { d.destroy_buffer(buffer, None) };
            return Err(dofray_engine::Error::NoDevice("no host-visible coherent memory for the present pass".into()));
        };
        let memory = match unsafe { d.allocate_memory(&vk::MemoryAllocateInfo::default().allocation_size(req.size).memory_type_index(type_index), None) } {
            Ok(m) => m,
            Err(e) => {
                unsafe { d.destroy_buffer(buffer, None) };
                return Err(err("vkAllocateMemory")(e));
            }
        };
        let mapped = unsafe { d.bind_buffer_memory(buffer, memory, 0) }.and_then(|_| unsafe { d.map_memory(memory, 0, size, vk::MemoryMapFlags::empty()) });
        match mapped {
            Ok(ptr) => Ok(HostBuffer { buffer, memory, ptr: ptr as *mut u8, size }),
            Err(e) => {
                unsafe {
                    d.destroy_buffer(buffer, None);
                    d.free_memory(memory, None);
                }
                Err(err("vkMapMemory")(e))
            }
        }
    }

    pub fn bytes(&mut self) -> &mut [u8] {
        unsafe { std::slice::from_raw_parts_mut(self.ptr, self.size as usize) }
    }

    pub fn destroy(self, d: &ash::Device) {
        unsafe {
            d.destroy_buffer(self.buffer, None);
            d.free_memory(self.memory, None);
        }
    }
}
