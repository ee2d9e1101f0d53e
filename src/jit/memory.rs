//! Code memory that outlives its module: a freed module's pages go back to a pool of the
//! [`super::Compiler`] and the next module writes its code into them, so compiling a law costs
//! two `mprotect`s (read+write to fill, read+execute to run) instead of a fresh `mmap`, its
//! first-touch page faults and the `munmap` (measured here: ~5 us against ~17 us a module).
//! Memory is never writable and executable at once, and a region is handed out again only after
//! the module that used it was freed (`free_memory`, i.e. when no law of it can run any more).
//! Each region is followed by an inaccessible guard page, so it is a mapping (VMA) of its own
//! and flipping it whole splits and merges nothing (~5 us for the two flips here, against ~10 us
//! for a page of a region that borders others). x86_64 only: its instruction cache is coherent
//! with stores, so rewritten code needs no flush.

use std::io;
use std::ptr;
use std::sync::{Arc, Mutex, PoisonError};

use cranelift_jit::{BranchProtection, JITMemoryKind, JITMemoryProvider, SystemMemoryProvider};
use cranelift_module::{ModuleError, ModuleResult};

/// Bytes of one region: one law of any usual size (a 100-node law is ~2.5 kB), or ~15 laws of a
/// batch. Larger code goes to Cranelift's own provider.
const REGION: usize = 16 * 1024;
/// Regions the pool keeps mapped (4 MB of address space, the pages each law touched resident);
/// more are unmapped when freed.
const KEEP: usize = 256;

/// A region's start address (page aligned), mapped `REGION` bytes long plus a guard page.
struct Region(*mut u8);

// SAFETY: a `Region` is an exclusively owned mapping; whoever holds it may use it from any
// thread.
unsafe impl Send for Region {}

/// The regions freed modules left, kept read+write.
#[derive(Default)]
pub(crate) struct CodePool {
    free: Mutex<Vec<Region>>,
}

impl CodePool {
    fn take(&self) -> io::Result<Region> {
        if let Some(r) = self
            .free
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .pop()
        {
            return Ok(r);
        }
        // SAFETY: a fresh anonymous private mapping; no existing memory is affected.
        let p = unsafe {
            libc::mmap(
                ptr::null_mut(),
                REGION + page_size(),
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_PRIVATE | libc::MAP_ANONYMOUS,
                -1,
                0,
            )
        };
        if p == libc::MAP_FAILED {
            return Err(io::Error::last_os_error());
        }
        let region = Region(p.cast());
        // SAFETY: the page after REGION bytes is inside the mapping just made.
        if let Err(e) = protect(
            unsafe { region.0.add(REGION) },
            page_size(),
            libc::PROT_NONE,
        ) {
            unmap(region);
            return Err(e);
        }
        Ok(region)
    }

    fn give_back(&self, r: Region) {
        let mut free = self.free.lock().unwrap_or_else(PoisonError::into_inner);
        if free.len() < KEEP {
            free.push(r);
        } else {
            drop(free);
            unmap(r);
        }
    }
}

impl Drop for CodePool {
    fn drop(&mut self) {
        let free = self.free.get_mut().unwrap_or_else(PoisonError::into_inner);
        for r in free.drain(..) {
            unmap(r);
        }
    }
}

/// Unmap a region no module uses any more (pooled, or its module freed).
fn unmap(r: Region) {
    // SAFETY: the region and its guard page were mapped together and nothing refers to them.
    unsafe { libc::munmap(r.0.cast(), REGION + page_size()) };
}

/// A region in use by one module: `used` bytes written so far; `sealed` once it is
/// read+execute (whole).
struct InUse {
    region: Region,
    used: usize,
    sealed: bool,
}

/// One module's memory: code in pooled regions; data objects and code larger than a region
/// (never made by a law of usual size) from Cranelift's own provider.
pub(crate) struct PooledMemory {
    pool: Arc<CodePool>,
    regions: Vec<InUse>,
    /// Whether the last region still takes code (false once it was finalised).
    open: bool,
    other: SystemMemoryProvider,
}

fn page_size() -> usize {
    // SAFETY: sysconf has no preconditions.
    let p = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    usize::try_from(p).unwrap_or(4096)
}

fn protect(p: *mut u8, len: usize, prot: libc::c_int) -> io::Result<()> {
    // SAFETY: callers pass a page-aligned part of a region they own.
    if unsafe { libc::mprotect(p.cast(), len, prot) } == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

impl PooledMemory {
    pub(crate) fn new(pool: Arc<CodePool>) -> PooledMemory {
        PooledMemory {
            pool,
            regions: Vec::new(),
            open: false,
            other: SystemMemoryProvider::new(),
        }
    }
}

impl JITMemoryProvider for PooledMemory {
    fn allocate(&mut self, size: usize, align: u64, kind: JITMemoryKind) -> io::Result<*mut u8> {
        let align = usize::try_from(align).unwrap_or(usize::MAX);
        if !matches!(kind, JITMemoryKind::Executable) || size > REGION || align > page_size() {
            return self.other.allocate(size, align as u64, kind);
        }
        if let Some(last) = self.regions.last_mut().filter(|_| self.open) {
            let start = last.used.div_ceil(align) * align;
            if start + size <= REGION {
                last.used = start + size;
                // SAFETY: start + size <= REGION, inside the mapping.
                return Ok(unsafe { last.region.0.add(start) });
            }
        }
        let region = self.pool.take()?;
        let p = region.0;
        self.regions.push(InUse {
            region,
            used: size,
            sealed: false,
        });
        self.open = true;
        Ok(p)
    }

    fn finalize(&mut self, branch_protection: BranchProtection) -> ModuleResult<()> {
        for r in self.regions.iter_mut().filter(|r| !r.sealed) {
            protect(r.region.0, REGION, libc::PROT_READ | libc::PROT_EXEC).map_err(|e| {
                ModuleError::Backend(
                    anyhow::Error::new(e).context("unable to make memory readable+executable"),
                )
            })?;
            r.sealed = true;
        }
        // Code written after this goes to a fresh region, never into sealed pages.
        self.open = false;
        self.other.finalize(branch_protection)
    }

    unsafe fn free_memory(&mut self) {
        for r in self.regions.drain(..) {
            // Writable again for the next module; if that fails the region is not reused.
            if !r.sealed || protect(r.region.0, REGION, libc::PROT_READ | libc::PROT_WRITE).is_ok()
            {
                self.pool.give_back(r.region);
            } else {
                // The module is being freed: no code of this region runs any more.
                unmap(r.region);
            }
        }
        // SAFETY: the caller guarantees no pointer into this module is used any more.
        unsafe { self.other.free_memory() };
    }
}
