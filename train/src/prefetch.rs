//! The batch prefetcher of the training loop: one thread builds the next batches (their items
//! in parallel on the rayon pool the backend shares; see `[train] workers`) while the network
//! runs, at most [`PREFETCH_DEPTH`] batches ahead.

use std::sync::Arc;
use std::sync::mpsc::{Receiver, sync_channel};
use std::thread::JoinHandle;

use morefusion_data::DataError;
use morefusion_model::input::FlatSample;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::training_set::TrainingSet;

/// Batches built ahead of the step that needs them.
pub const PREFETCH_DEPTH: usize = 2;

/// One batch: its iteration and its items (or the error building them).
pub type Batch = (usize, Result<Vec<FlatSample>, DataError>);

/// What the batches of a run are drawn from.
#[derive(Debug, Clone, Copy)]
pub struct BatchPlan {
    /// The run seed (data order and per-item draws).
    pub seed: u64,
    /// Items per batch.
    pub batch: usize,
    /// Iterations per epoch.
    pub iterations_per_epoch: usize,
}

/// A running prefetcher of the batches of iterations `start..end`, in order. Dropping it
/// stops the thread after the batch it is building and waits for it.
pub struct Prefetch {
    rx: Option<Receiver<Batch>>,
    thread: Option<JoinHandle<()>>,
}

impl Prefetch {
    /// Starts building the batches of iterations `start..end` of `ds` (the data order of
    /// [`batch_indices`], each epoch's item draws set by `set_epoch`).
    pub fn start(ds: Arc<TrainingSet>, plan: BatchPlan, start: usize, end: usize) -> Self {
        let (tx, rx) = sync_channel::<Batch>(PREFETCH_DEPTH);
        let ipe = plan.iterations_per_epoch;
        let thread = std::thread::spawn(move || {
            for it in start..end {
                ds.set_epoch((it / ipe) as u64);
                let idx = batch_indices(plan.seed, ds.len(), plan.batch, ipe, it);
                let items: Result<Vec<FlatSample>, DataError> =
                    idx.par_iter().map(|&i| ds.item(i)).collect();
                if tx.send((it, items)).is_err() {
                    return;
                }
            }
        });
        Self {
            rx: Some(rx),
            thread: Some(thread),
        }
    }

    /// The batches in iteration order, until `end`.
    pub fn batches(&self) -> impl Iterator<Item = Batch> + '_ {
        self.rx.iter().flat_map(|rx| rx.iter())
    }
}

impl Drop for Prefetch {
    fn drop(&mut self) {
        // Closing the channel makes the thread's next send fail, so it returns.
        drop(self.rx.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The dataset indices of training iteration `it`: position `it % ipe` of epoch `it / ipe`'s
/// permutation (seeded by the run seed and the epoch), wrapping at the end.
pub fn batch_indices(seed: u64, len: usize, batch: usize, ipe: usize, it: usize) -> Vec<usize> {
    let epoch = it / ipe;
    let pos = it % ipe;
    let mut perm: Vec<usize> = (0..len).collect();
    let mut rng =
        ChaCha8Rng::seed_from_u64(seed ^ (epoch as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    perm.shuffle(&mut rng);
    (0..batch).map(|j| perm[(pos * batch + j) % len]).collect()
}
