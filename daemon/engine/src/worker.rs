//! A tiny persistent second thread: runs one borrowed job while the caller runs another.
//!
//! Spawning threads per tick would allocate and cost tens of microseconds; this hands a job
//! pointer to a parked thread instead. The caller always waits for the job to finish before
//! returning (also while unwinding), which is what makes lending it borrowed data sound.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};
use std::thread::JoinHandle;

type Job = dyn Fn() + Sync;

#[derive(Default)]
struct State {
    /// Lifetime-erased job; valid until `done` is set (see `run_pair`).
    job: Option<*const Job>,
    done: bool,
    panicked: bool,
    quit: bool,
}

// SAFETY: the raw job pointer is only dereferenced while `run_pair` keeps the job alive, and
// the job is `Sync`, so running it from the worker thread is allowed.
unsafe impl Send for State {}

struct Shared {
    state: Mutex<State>,
    wake: Condvar,
    finished: Condvar,
}

fn lock(m: &Mutex<State>) -> MutexGuard<'_, State> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

pub struct Worker {
    shared: Arc<Shared>,
    handle: Option<JoinHandle<()>>,
}

impl Worker {
    pub fn spawn() -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            state: Mutex::new(State::default()),
            wake: Condvar::new(),
            finished: Condvar::new(),
        });
        let s = shared.clone();
        let handle = std::thread::Builder::new()
            .name("hatn-engine-1".into())
            .spawn(move || worker_loop(&s))?;
        Ok(Self {
            shared,
            handle: Some(handle),
        })
    }

    /// Runs `here` on the calling thread and `there` on the worker, returning when both are done.
    /// Panics (after both finished) if `there` panicked. Only `there` crosses threads, so only
    /// it must be `Sync`.
    pub fn run_pair<'a>(&self, here: &'a (dyn Fn() + 'a), there: &'a (dyn Fn() + Sync + 'a)) {
        // SAFETY: only the lifetime is erased; `WaitForWorker` below blocks until the worker
        // has finished with the pointer, on return and on unwind alike.
        let erased: *const Job =
            unsafe { std::mem::transmute::<&'a (dyn Fn() + Sync + 'a), &'static Job>(there) };
        {
            let mut st = lock(&self.shared.state);
            st.job = Some(erased);
            st.done = false;
            st.panicked = false;
        }
        self.shared.wake.notify_one();
        let wait = WaitForWorker(&self.shared);
        here();
        drop(wait);
        if lock(&self.shared.state).panicked {
            panic!("engine worker thread panicked");
        }
    }
}

struct WaitForWorker<'a>(&'a Shared);

impl Drop for WaitForWorker<'_> {
    fn drop(&mut self) {
        let mut st = lock(&self.0.state);
        while !st.done {
            st = self
                .0
                .finished
                .wait(st)
                .unwrap_or_else(PoisonError::into_inner);
        }
    }
}

fn worker_loop(shared: &Shared) {
    loop {
        let job = {
            let mut st = lock(&shared.state);
            loop {
                if st.quit {
                    return;
                }
                if let Some(j) = st.job.take() {
                    break j;
                }
                st = shared.wake.wait(st).unwrap_or_else(PoisonError::into_inner);
            }
        };
        // SAFETY: `run_pair` keeps the job alive until `done` is set below.
        let r = catch_unwind(AssertUnwindSafe(|| unsafe { (*job)() }));
        let mut st = lock(&shared.state);
        st.panicked = r.is_err();
        st.done = true;
        drop(st);
        shared.finished.notify_all();
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        lock(&self.shared.state).quit = true;
        self.shared.wake.notify_all();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn both_halves_run() {
        let w = Worker::spawn().unwrap();
        let data = vec![1usize; 1000];
        for _ in 0..100 {
            let a = AtomicUsize::new(0);
            let b = AtomicUsize::new(0);
            w.run_pair(
                &|| a.store(data[..500].iter().sum(), Ordering::Relaxed),
                &|| b.store(data[500..].iter().sum(), Ordering::Relaxed),
            );
            assert_eq!(a.load(Ordering::Relaxed) + b.load(Ordering::Relaxed), 1000);
        }
    }

    #[test]
    fn worker_panic_is_reported_not_lost() {
        let w = Worker::spawn().unwrap();
        let r = catch_unwind(AssertUnwindSafe(|| w.run_pair(&|| {}, &|| panic!("boom"))));
        assert!(r.is_err());
        // Still usable afterwards.
        let n = AtomicUsize::new(0);
        w.run_pair(&|| {}, &|| {
            n.fetch_add(1, Ordering::Relaxed);
        });
        assert_eq!(n.load(Ordering::Relaxed), 1);
    }
}
