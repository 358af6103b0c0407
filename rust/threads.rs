//! The thread pool the kernels run on.
//!
//! By default the kernels use rayon's global pool (one thread per CPU, or
//! `RAYON_NUM_THREADS`). [`set_num_threads`] replaces it, at any time, by a pool of its own
//! size: a process that shares its machine (a Ray worker given one CPU, a test) sets the
//! core to the CPUs it was given. [`install`] runs a kernel call on the current pool.

use crate::error::{InputError, Result};
use std::sync::{Arc, PoisonError, RwLock};

static POOL: RwLock<Option<Arc<rayon::ThreadPool>>> = RwLock::new(None);

/// Sets the number of threads of the kernels' pool; `0` returns to rayon's global pool.
pub fn set_num_threads(n: usize) -> Result<()> {
    let pool = if n == 0 {
        None
    } else {
        let built = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .thread_name(|i| format!("mace-{i}"))
            .build()
            .map_err(|e| InputError::new("n", format!("cannot start {n} threads: {e}")))?;
        Some(Arc::new(built))
    };
    *POOL.write().unwrap_or_else(PoisonError::into_inner) = pool;
    Ok(())
}

fn current() -> Option<Arc<rayon::ThreadPool>> {
    POOL.read().unwrap_or_else(PoisonError::into_inner).clone()
}

/// The number of threads a kernel call runs on.
pub fn num_threads() -> usize {
    current().map_or_else(rayon::current_num_threads, |p| p.current_num_threads())
}

/// Runs `f` on the kernels' pool (a pool set by [`set_num_threads`], else the global one).
pub fn install<T: Send, F: FnOnce() -> T + Send>(f: F) -> T {
    match current() {
        Some(pool) => pool.install(f),
        None => f(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rayon::prelude::*;

    #[test]
    fn set_size_is_used_and_zero_restores_the_global_pool() {
        set_num_threads(3).unwrap();
        assert_eq!(num_threads(), 3);
        let seen = install(|| {
            (0..64)
                .into_par_iter()
                .map(|_| rayon::current_num_threads())
                .max()
        });
        assert_eq!(seen, Some(3));
        set_num_threads(1).unwrap();
        assert_eq!(install(rayon::current_num_threads), 1);
        set_num_threads(0).unwrap();
        assert_eq!(num_threads(), rayon::current_num_threads());
    }
}
