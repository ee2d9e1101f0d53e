//! Code memory for the JIT's modules, recycled through a pool owned by the compiler: a freed
//! module's pages go back to the pool (made writable again) instead of being unmapped, so the
//! next module neither maps fresh pages nor takes their first-touch page faults. Profiled on a
//! one-node law, mapping, faulting, protecting and unmapping were ~40 % of its compile and free
//! (docs/performance.md).
//!
//! Pages are never writable and executable at once: a chunk is read+execute from its module's
//! finalisation until the module is freed, and read+write otherwise. Only used on x86_64, whose
//! instruction fetch is coherent with data writes (other targets need an icache flush that
//! Cranelift's own provider does; they keep it). Nothing here may hand a chunk to two modules.

use std::io;
use std::ptr;
use std::sync::{Arc, Mutex, PoisonError};

use cranelift_jit::{BranchProtection, JITMemoryKind, JITMemoryProvider};
use cranelift_module::{ModuleError, ModuleResult};

/// Size of a pooled chunk: one 30-node law is ~0.8 kB of code, a batch of 100 such laws ~6
/// chunks. Larger requests get a mapping of their own, unmapped when freed.
const CHUNK: usize = 16 * 1024;
/// Chunks the pool keeps at most (16 MB of address space; only touched pages are resident).
const MAX_POOLED: usize = 1024;
/// Chunks mapped at once when the pool is empty (one `mmap` instead of several).
const SLAB: usize = 8;

/// One mapping (or a chunk-sized piece of one), read+write while in the pool.
struct Chunk {
    ptr: *mut u8,
    len: usize,
}

// SAFETY: a chunk is plain memory owned by exactly one pool or one module at a time.
unsafe impl Send for Chunk {}

fn os_error(context: &'static str) -> io::Error {
    let e = io::Error::last_os_error();
    io::Error::new(e.kind(), format!("{context}: {e}"))
}

fn map(len: usize) -> io::Result<*mut u8> {
    // SAFETY: an anonymous private mapping at an address the kernel chooses.
    let p = unsafe {
        libc::mmap(
            ptr::null_mut(),
            len,
            libc::PROT_READ | libc::PROT_WRITE,
            libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
            -1,
            0,
        )
    };
    if p == libc::MAP_FAILED {
        return Err(os_error("mmap of JIT code memory"));
    }
    Ok(p.cast())
}

fn protect(c: &Chunk, prot: libc::c_int) -> io::Result<()> {
    // SAFETY: `c` is a page-aligned range of a mapping this module made.
    if unsafe { libc::mprotect(c.ptr.cast(), c.len, prot) } != 0 {
        return Err(os_error("mprotect of JIT code memory"));
    }
    Ok(())
}

fn unmap(c: Chunk) {
    // SAFETY: `c` is a range of a mapping this module made, owned by nobody else. A failure
    // leaves the pages mapped (a leak, never unsoundness).
    unsafe { libc::munmap(c.ptr.cast(), c.len) };
}

/// Free chunks (read+write), shared by a compiler and every module it made.
#[derive(Default)]
pub(crate) struct CodePool {
    free: Mutex<Vec<Chunk>>,
}

impl CodePool {
    fn take(&self, size: usize) -> io::Result<Chunk> {
        if size > CHUNK {
            let page = page_size();
            let len = size.div_ceil(page) * page;
            return Ok(Chunk {
                ptr: map(len)?,
                len,
            });
        }
        let mut free = self.free.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(c) = free.pop() {
            return Ok(c);
        }
        let base = map(CHUNK * SLAB)?;
        for k in 1..SLAB {
            free.push(Chunk {
                // SAFETY: within the slab just mapped.
                ptr: unsafe { base.add(k * CHUNK) },
                len: CHUNK,
            });
        }
        Ok(Chunk {
            ptr: base,
            len: CHUNK,
        })
    }

    /// Take back a module's chunks. The caller guarantees no code in them runs any more.
    fn give_back(&self, chunks: Vec<Chunk>, executable_or_readonly: bool) {
        let mut free = self.free.lock().unwrap_or_else(PoisonError::into_inner);
        for c in chunks {
            let writable =
                !executable_or_readonly || protect(&c, libc::PROT_READ | libc::PROT_WRITE).is_ok();
            if c.len == CHUNK && writable && free.len() < MAX_POOLED {
                free.push(c);
            } else {
                unmap(c);
            }
        }
    }

    /// Chunks waiting in the pool.
    #[cfg(test)]
    fn pooled(&self) -> usize {
        self.free
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .len()
    }
}

impl Drop for CodePool {
    fn drop(&mut self) {
        let free = std::mem::take(self.free.get_mut().unwrap_or_else(PoisonError::into_inner));
        // Pooled chunks belong to no module; pieces of one slab are unmapped one by one.
        free.into_iter().for_each(unmap);
    }
}

fn page_size() -> usize {
    // SAFETY: sysconf has no preconditions.
    let p = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    usize::try_from(p).ok().filter(|&p| p > 0).unwrap_or(4096)
}

/// Chunks of one kind of memory of one module, filled front to back.
#[derive(Default)]
struct Region {
    chunks: Vec<Chunk>,
    /// Chunks before this index are finalised (protected): never written again.
    protected: usize,
    /// Fill level of the last chunk.
    pos: usize,
}

impl Region {
    fn allocate(&mut self, pool: &CodePool, size: usize, align: u64) -> io::Result<*mut u8> {
        let align = usize::try_from(align)
            .ok()
            .filter(|a| a.is_power_of_two())
            .ok_or_else(|| io::Error::other("JIT allocation alignment is not a power of two"))?;
        if self.chunks.len() > self.protected
            && let Some(last) = self.chunks.last()
        {
            let start = self.pos.next_multiple_of(align);
            if start.checked_add(size).is_some_and(|end| end <= last.len) {
                self.pos = start + size;
                // SAFETY: `start + size <= last.len`, inside the chunk.
                return Ok(unsafe { last.ptr.add(start) });
            }
        }
        // A fresh chunk is page aligned, so any alignment up to a page holds at offset 0.
        let c = pool.take(size.max(1))?;
        let p = c.ptr;
        self.chunks.push(c);
        self.pos = size;
        Ok(p)
    }

    fn protect_new(&mut self, prot: libc::c_int) -> io::Result<()> {
        for c in &self.chunks[self.protected..] {
            protect(c, prot)?;
        }
        self.protected = self.chunks.len();
        Ok(())
    }
}

/// One module's memory provider, drawing on a [`CodePool`].
pub(crate) struct PooledMemory {
    pool: Arc<CodePool>,
    code: Region,
    readonly: Region,
    writable: Region,
}

impl PooledMemory {
    pub(crate) fn new(pool: Arc<CodePool>) -> PooledMemory {
        PooledMemory {
            pool,
            code: Region::default(),
            readonly: Region::default(),
            writable: Region::default(),
        }
    }
}

impl JITMemoryProvider for PooledMemory {
    fn allocate(&mut self, size: usize, align: u64, kind: JITMemoryKind) -> io::Result<*mut u8> {
        let r = match kind {
            JITMemoryKind::Executable => &mut self.code,
            JITMemoryKind::ReadOnly => &mut self.readonly,
            JITMemoryKind::Writable => &mut self.writable,
        };
        r.allocate(&self.pool, size, align)
    }

    unsafe fn free_memory(&mut self) {
        let code = std::mem::take(&mut self.code.chunks);
        let readonly = std::mem::take(&mut self.readonly.chunks);
        let writable = std::mem::take(&mut self.writable.chunks);
        self.pool.give_back(code, true);
        self.pool.give_back(readonly, true);
        self.pool.give_back(writable, false);
        self.code = Region::default();
        self.readonly = Region::default();
        self.writable = Region::default();
    }

    fn finalize(&mut self, _branch_protection: BranchProtection) -> ModuleResult<()> {
        let backend = |e: io::Error| ModuleError::Backend(e.into());
        self.readonly
            .protect_new(libc::PROT_READ)
            .map_err(backend)?;
        self.code
            .protect_new(libc::PROT_READ | libc::PROT_EXEC)
            .map_err(backend)
    }
}

// Like Cranelift's own provider, a module that is dropped without `free_memory` leaks its
// chunks: function pointers into it may still be live.

#[cfg(test)]
mod tests {
    use super::*;

    /// Freed chunks return to the pool and are handed out again, writable; a request larger
    /// than a chunk gets its own mapping, which is not pooled.
    #[test]
    fn freed_chunks_are_reused_writable() {
        let pool = Arc::new(CodePool::default());
        let mut m = PooledMemory::new(Arc::clone(&pool));
        let a = m.allocate(100, 16, JITMemoryKind::Executable).unwrap();
        let b = m.allocate(100, 16, JITMemoryKind::Executable).unwrap();
        assert_eq!(b as usize - a as usize, 112, "bump allocation, aligned");
        let big = m
            .allocate(CHUNK + 1, 16, JITMemoryKind::Executable)
            .unwrap();
        // SAFETY: both were just allocated writable.
        unsafe {
            a.write(0xc3);
            big.add(CHUNK).write(0xc3);
        }
        m.finalize(BranchProtection::None).unwrap();
        // After finalisation a new allocation starts a new chunk (the old ones are protected).
        let c = m.allocate(8, 8, JITMemoryKind::Executable).unwrap();
        assert_eq!(c as usize % page_size(), 0);
        let pooled = pool.pooled();
        // SAFETY: nothing runs code of `m`.
        unsafe { m.free_memory() };
        assert_eq!(
            pool.pooled(),
            pooled + 2,
            "two chunks back, the big one unmapped"
        );
        let mut n = PooledMemory::new(Arc::clone(&pool));
        let d = n.allocate(64, 16, JITMemoryKind::Executable).unwrap();
        // SAFETY: a pooled chunk is read+write.
        unsafe { d.write_bytes(0x90, 64) };
        unsafe { n.free_memory() };
    }
}
