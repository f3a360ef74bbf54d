//! The host's progress, multithread and memory suites. Each records what the plugin asked
//! for, so the tests can check the plugin used them as the OFX reference says (progress
//! bars started once, updated, ended, from the thread that called the action; memory freed).

use super::{effect, stat, Effect};
use openfx_sys as ofx;
use std::collections::HashMap;
use std::ffi::{c_char, c_int, c_uint, c_void, CStr};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::thread::ThreadId;

/// One progress suite call.
#[derive(Clone, Debug, PartialEq)]
pub enum ProgressCall {
    Start(String),
    Update(f64),
    End,
}

/// Progress suite state of an effect instance.
#[derive(Default)]
pub(super) struct ProgressLog {
    pub calls: Vec<(ProgressCall, ThreadId)>,
    pub running: bool,
    /// Answer kOfxStatReplyNo (abort) from this many updates on.
    pub abort_after: Option<usize>,
    pub updates: usize,
}

unsafe fn log<'a>(h: *mut c_void) -> Option<std::sync::MutexGuard<'a, ProgressLog>> {
    (!h.is_null()).then(|| effect(h.cast()).progress.lock().unwrap())
}

unsafe extern "C" fn progress_start_v2(
    h: *mut c_void,
    message: *const c_char,
    _id: *const c_char,
) -> ofx::OfxStatus {
    let Some(mut l) = log(h) else {
        return stat::ERR_BAD_HANDLE;
    };
    // Precondition (OFX reference): no progress display is ongoing for this instance.
    if l.running {
        return stat::FAILED;
    }
    l.running = true;
    let label = CStr::from_ptr(message).to_string_lossy().into_owned();
    l.calls
        .push((ProgressCall::Start(label), std::thread::current().id()));
    stat::OK
}
unsafe extern "C" fn progress_start_v1(h: *mut c_void, label: *const c_char) -> ofx::OfxStatus {
    progress_start_v2(h, label, std::ptr::null())
}
unsafe extern "C" fn progress_update(h: *mut c_void, f: f64) -> ofx::OfxStatus {
    let Some(mut l) = log(h) else {
        return stat::ERR_BAD_HANDLE;
    };
    if !l.running {
        return stat::ERR_BAD_HANDLE;
    }
    l.updates += 1;
    l.calls
        .push((ProgressCall::Update(f), std::thread::current().id()));
    match l.abort_after {
        Some(n) if l.updates >= n => stat::REPLY_NO,
        _ => stat::OK,
    }
}
unsafe extern "C" fn progress_end(h: *mut c_void) -> ofx::OfxStatus {
    let Some(mut l) = log(h) else {
        return stat::ERR_BAD_HANDLE;
    };
    if !l.running {
        return stat::ERR_BAD_HANDLE;
    }
    l.running = false;
    l.calls
        .push((ProgressCall::End, std::thread::current().id()));
    stat::OK
}

pub(super) static PROGRESS_V1: ofx::OfxProgressSuiteV1 = ofx::OfxProgressSuiteV1 {
    progressStart: Some(progress_start_v1),
    progressUpdate: Some(progress_update),
    progressEnd: Some(progress_end),
};
pub(super) static PROGRESS_V2: ofx::OfxProgressSuiteV2 = ofx::OfxProgressSuiteV2 {
    progressStart: Some(progress_start_v2),
    progressUpdate: Some(progress_update),
    progressEnd: Some(progress_end),
};

// ---- multithread suite (the mutex functions are left out: the plugin uses none) ----

/// CPUs the host offers plugins.
pub const HOST_CPUS: c_uint = 2;
/// multiThreadNumCPUs calls so far (all instances).
pub static CPU_QUERIES: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    static THREAD_INDEX: std::cell::Cell<Option<c_uint>> = const { std::cell::Cell::new(None) };
}

unsafe extern "C" fn multi_thread(
    func: ofx::OfxThreadFunctionV1,
    n: c_uint,
    arg: *mut c_void,
) -> ofx::OfxStatus {
    let Some(f) = func else {
        return stat::FAILED;
    };
    if THREAD_INDEX.get().is_some() {
        return stat::ERR_EXISTS;
    }
    let arg = arg as usize;
    std::thread::scope(|s| {
        for i in 0..n {
            s.spawn(move || {
                THREAD_INDEX.set(Some(i));
                f(i, n, arg as *mut c_void);
            });
        }
    });
    stat::OK
}
unsafe extern "C" fn num_cpus(n: *mut c_uint) -> ofx::OfxStatus {
    CPU_QUERIES.fetch_add(1, Ordering::SeqCst);
    *n = HOST_CPUS;
    stat::OK
}
unsafe extern "C" fn thread_index(i: *mut c_uint) -> ofx::OfxStatus {
    *i = THREAD_INDEX.get().unwrap_or(0);
    stat::OK
}
unsafe extern "C" fn is_spawned() -> c_int {
    THREAD_INDEX.get().is_some() as c_int
}

pub(super) static MULTI_THREAD: ofx::OfxMultiThreadSuiteV1 = ofx::OfxMultiThreadSuiteV1 {
    multiThread: Some(multi_thread),
    multiThreadNumCPUs: Some(num_cpus),
    multiThreadIndex: Some(thread_index),
    multiThreadIsSpawnedThread: Some(is_spawned),
    mutexCreate: None,
    mutexDestroy: None,
    mutexLock: None,
    mutexUnLock: None,
    mutexTryLock: None,
};

// ---- memory suite ----

/// Live host allocations: address → (owning instance handle, layout).
static LIVE: Mutex<Option<HashMap<usize, (usize, std::alloc::Layout)>>> = Mutex::new(None);

unsafe extern "C" fn memory_alloc(
    h: *mut c_void,
    n: usize,
    out: *mut *mut c_void,
) -> ofx::OfxStatus {
    let Ok(layout) = std::alloc::Layout::from_size_align(n.max(1), 16) else {
        return stat::ERR_MEMORY;
    };
    let p = std::alloc::alloc(layout);
    if p.is_null() {
        return stat::ERR_MEMORY;
    }
    if !h.is_null() {
        effect(h.cast()).allocations.fetch_add(1, Ordering::SeqCst);
    }
    LIVE.lock()
        .unwrap()
        .get_or_insert_with(HashMap::new)
        .insert(p as usize, (h as usize, layout));
    *out = p.cast();
    stat::OK
}
unsafe extern "C" fn memory_free(p: *mut c_void) -> ofx::OfxStatus {
    let entry = LIVE
        .lock()
        .unwrap()
        .get_or_insert_with(HashMap::new)
        .remove(&(p as usize));
    match entry {
        Some((_, layout)) => {
            std::alloc::dealloc(p.cast(), layout);
            stat::OK
        }
        None => stat::ERR_BAD_HANDLE,
    }
}

pub(super) static MEMORY: ofx::OfxMemorySuiteV1 = ofx::OfxMemorySuiteV1 {
    memoryAlloc: Some(memory_alloc),
    memoryFree: Some(memory_free),
};

/// Host allocations of instance `e` not yet freed.
pub(super) fn live_allocations(e: *const Effect) -> usize {
    LIVE.lock()
        .unwrap()
        .get_or_insert_with(HashMap::new)
        .values()
        .filter(|(owner, _)| *owner == e as usize)
        .count()
}
