//! Device memory: every buffer is named, counted and checked against a budget.
//!
//! Place in the frame: each stage allocates its buffers here, and a buffer gives its memory back
//! when it is dropped. The engine reports current and
//! peak bytes per name and in total, and a request that would take the total over the budget
//! fails with `Error::Budget` before any device memory is touched, so an over-budget frame is an
//! error the caller can handle, never a device loss.
//!
//! The budget is never unlimited: without one given, it is [`default_budget`], a share of the
//! device's largest device-local heap, so that a frame too large for the device fails with an
//! error that names the buffer instead of exhausting the machine (lavapipe's heap is host RAM).

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::rc::Rc;

use ash::vk;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme, Allocator, AllocatorCreateDesc};
pub use gpu_allocator::MemoryLocation;

use crate::error::{Error, Result, VkContext};
use crate::vk::Context;

/// A buffer and its memory. Dropping it destroys the buffer and gives its bytes back to the
/// [`Memory`] that made it (which it keeps alive), so that no path, early returns included,
/// leaks one or frees one twice.
pub struct Buffer {
    /// The Vulkan buffer handle, for descriptors and commands.
    pub raw: vk::Buffer,
    /// Bytes asked for (the allocation may be larger).
    pub size: u64,
    /// Its name in the memory report (`<stage>.<buffer>`).
    pub name: String,
    /// Where it lives: device-local, or host-visible for uploads and readbacks.
    pub location: MemoryLocation,
    allocation: Option<Allocation>,
    /// Bytes charged against the budget (the allocation's size, alignment included).
    charged: u64,
    ledger: Rc<RefCell<Ledger>>,
}

impl Buffer {
    /// The mapped bytes of a host-visible buffer.
    pub fn mapped(&self) -> Option<&[u8]> {
        self.allocation.as_ref()?.mapped_slice().map(|s| &s[..self.size as usize])
    }
    /// The mapped bytes of a host-visible buffer, writable.
    pub fn mapped_mut(&mut self) -> Option<&mut [u8]> {
        let size = self.size as usize;
        self.allocation.as_mut()?.mapped_slice_mut().map(|s| &mut s[..size])
    }
    /// The whole buffer as a descriptor's buffer info.
    pub fn info(&self) -> vk::DescriptorBufferInfo {
        vk::DescriptorBufferInfo { buffer: self.raw, offset: 0, range: self.size }
    }
}

impl Drop for Buffer {
    fn drop(&mut self) {
        let mut ledger = self.ledger.borrow_mut();
        // After a timed-out submission the buffer may still be in use by the device: it is
        // leaked, not destroyed (the count still drops, so that the error paths balance).
        if ledger.ctx.is_abandoned() {
            std::mem::forget(self.allocation.take());
        } else {
            unsafe { ledger.ctx.device.destroy_buffer(self.raw, None) };
            if let (Some(a), Some(allocator)) = (self.allocation.take(), ledger.allocator.as_mut()) {
                let _ = allocator.free(a);
            }
        }
        ledger.release(&self.name, self.charged);
    }
}

/// Current and peak bytes, per buffer name and in total.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct MemoryReport {
    /// Bytes held now, all buffers.
    pub current_bytes: u64,
    /// Most bytes held at any moment since the last reset of the peaks.
    pub peak_bytes: u64,
    /// Peak bytes held under each name (names are reused by a stage from frame to frame).
    pub peak_by_name: BTreeMap<String, u64>,
    /// Bytes held now under each name.
    pub current_by_name: BTreeMap<String, u64>,
    /// What was held, per name, at the moment the total peaked: the buffers that make the peak.
    pub at_peak_by_name: BTreeMap<String, u64>,
    /// The budget allocations are checked against, bytes.
    pub budget_bytes: Option<u64>,
}

/// Share of the largest device-local heap the default budget takes (the rest is left to the
/// driver, the application and, on lavapipe, the host).
const DEFAULT_HEAP_SHARE: (u64, u64) = (3, 4);

/// The budget used when none is given: 3/4 of the largest device-local memory heap (of the
/// largest heap where none is device-local).
pub fn default_budget(ctx: &Context) -> u64 {
    let props = unsafe { ctx.instance.get_physical_device_memory_properties(ctx.physical_device) };
    let heaps = &props.memory_heaps[..props.memory_heap_count as usize];
    let largest = |local: bool| {
        heaps
            .iter()
            .filter(|h| !local || h.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL))
            .map(|h| h.size)
            .max()
    };
    let heap = largest(true).or_else(|| largest(false)).unwrap_or(0);
    heap / DEFAULT_HEAP_SHARE.1 * DEFAULT_HEAP_SHARE.0
}

/// MiB to bytes, refusing a count whose bytes do not fit in 64 bits (`m << 20` would wrap).
pub fn mib_to_bytes(mib: u64) -> Result<u64> {
    mib.checked_mul(1 << 20)
        .ok_or_else(|| Error::Settings(format!("a memory budget of {mib} MiB does not fit in 64 bits of bytes")))
}

/// The allocator and the budget's accounting, shared by the [`Memory`] handle and every
/// [`Buffer`] it made: the allocator goes (before the device) when the last of them does.
struct Ledger {
    allocator: Option<Allocator>,
    current_by_name: BTreeMap<String, u64>,
    peak_by_name: BTreeMap<String, u64>,
    at_peak_by_name: BTreeMap<String, u64>,
    current: u64,
    peak: u64,
    budget: u64,
    /// What `None` means: [`default_budget`] of this device.
    default_budget: u64,
    ctx: Context,
}

impl Ledger {
    fn charge(&mut self, name: &str, charged: u64) {
        self.current += charged;
        let cur = self.current_by_name.entry(name.to_string()).or_insert(0);
        *cur += charged;
        let peak = self.peak_by_name.entry(name.to_string()).or_insert(0);
        *peak = (*peak).max(*cur);
        if self.current > self.peak {
            self.peak = self.current;
            self.at_peak_by_name = self.current_by_name.clone();
        }
    }

    fn release(&mut self, name: &str, charged: u64) {
        self.current -= charged;
        if let Some(c) = self.current_by_name.get_mut(name) {
            *c -= charged;
            if *c == 0 {
                self.current_by_name.remove(name);
            }
        }
    }
}

impl Drop for Ledger {
    fn drop(&mut self) {
        // After a timed-out submission the device may still use the memory: leaked, not freed.
        if self.ctx.is_abandoned() {
            std::mem::forget(self.allocator.take());
        }
        // Otherwise the allocator drops here, before `ctx` (and so before the device).
        self.allocator = None;
    }
}

/// The engine's device memory: a handle on the shared allocator and budget (clones share them).
#[derive(Clone)]
pub struct Memory {
    ledger: Rc<RefCell<Ledger>>,
}

impl Memory {
    /// `budget`: bytes, or `None` for [`default_budget`].
    pub fn new(ctx: &Context, budget: Option<u64>) -> Result<Self> {
        let default_budget = default_budget(ctx);
        let allocator = Allocator::new(&AllocatorCreateDesc {
            instance: ctx.instance.clone(),
            device: ctx.device.clone(),
            physical_device: ctx.physical_device,
            debug_settings: Default::default(),
            buffer_device_address: false,
            allocation_sizes: Default::default(),
        })
        .map_err(|e| Error::Allocation { name: "allocator".into(), message: e.to_string() })?;
        let ledger = Ledger {
            allocator: Some(allocator),
            current_by_name: BTreeMap::new(),
            peak_by_name: BTreeMap::new(),
            at_peak_by_name: BTreeMap::new(),
            current: 0,
            peak: 0,
            budget: budget.unwrap_or(default_budget),
            default_budget,
            ctx: ctx.clone(),
        };
        Ok(Memory { ledger: Rc::new(RefCell::new(ledger)) })
    }

    /// Bytes, or `None` for the device's default.
    pub fn set_budget(&self, budget: Option<u64>) {
        let mut l = self.ledger.borrow_mut();
        l.budget = budget.unwrap_or(l.default_budget);
    }

    /// Creates a named buffer. Fails with `Error::Budget` when it would exceed the budget.
    pub fn create_buffer(&self, name: &str, size: u64, usage: vk::BufferUsageFlags, location: MemoryLocation) -> Result<Buffer> {
        let mut ledger = self.ledger.borrow_mut();
        let l = &mut *ledger;
        let ctx = &l.ctx;
        // Zero-sized buffers are invalid in Vulkan; an empty array still gets a minimal buffer so
        // that its binding is valid.
        let size = size.max(16);
        if size > ctx.limits.max_storage_buffer_range as u64 && usage.contains(vk::BufferUsageFlags::STORAGE_BUFFER) {
            return Err(Error::Allocation {
                name: name.into(),
                message: format!(
                    "{size} bytes exceeds the device's maxStorageBufferRange of {} bytes",
                    ctx.limits.max_storage_buffer_range
                ),
            });
        }
        // A storage buffer may also be read as a texel buffer (`BindingKind::TexelBuffer`).
        let usage = if usage.contains(vk::BufferUsageFlags::STORAGE_BUFFER) { usage | vk::BufferUsageFlags::STORAGE_TEXEL_BUFFER } else { usage };
        let info = vk::BufferCreateInfo::default().size(size).usage(usage).sharing_mode(vk::SharingMode::EXCLUSIVE);
        let raw = unsafe { ctx.device.create_buffer(&info, None) }.vk("vkCreateBuffer")?;
        let requirements = unsafe { ctx.device.get_buffer_memory_requirements(raw) };
        let would_be = l.current.saturating_add(requirements.size);
        if would_be > l.budget {
            unsafe { ctx.device.destroy_buffer(raw, None) };
            return Err(Error::Budget { name: name.into(), requested: requirements.size, would_be, budget: l.budget });
        }
        let allocator = l.allocator.as_mut().expect("allocator lives as long as the ledger");
        let allocation = allocator.allocate(&AllocationCreateDesc {
            name,
            requirements,
            location,
            linear: true,
            allocation_scheme: AllocationScheme::GpuAllocatorManaged,
        });
        let allocation = match allocation {
            Ok(a) => a,
            Err(e) => {
                unsafe { ctx.device.destroy_buffer(raw, None) };
                return Err(Error::Allocation { name: name.into(), message: e.to_string() });
            }
        };
        if let Err(e) = unsafe { ctx.device.bind_buffer_memory(raw, allocation.memory(), allocation.offset()) } {
            unsafe { ctx.device.destroy_buffer(raw, None) };
            let _ = allocator.free(allocation);
            return Err(Error::Vulkan { call: "vkBindBufferMemory", result: e });
        }
        ctx.set_name(raw, name);
        l.charge(name, requirements.size);
        Ok(Buffer {
            raw,
            size,
            name: name.to_string(),
            location,
            allocation: Some(allocation),
            charged: requirements.size,
            ledger: self.ledger.clone(),
        })
    }

    /// Forgets the peaks (a new frame or a new measurement starts).
    pub fn reset_peaks(&self) {
        let mut l = self.ledger.borrow_mut();
        l.peak = l.current;
        l.peak_by_name = l.current_by_name.clone();
        l.at_peak_by_name = l.current_by_name.clone();
    }

    /// A snapshot of the current and peak bytes, per name and in total.
    pub fn report(&self) -> MemoryReport {
        let l = self.ledger.borrow();
        MemoryReport {
            current_bytes: l.current,
            peak_bytes: l.peak,
            peak_by_name: l.peak_by_name.clone(),
            current_by_name: l.current_by_name.clone(),
            at_peak_by_name: l.at_peak_by_name.clone(),
            budget_bytes: Some(l.budget),
        }
    }
}
