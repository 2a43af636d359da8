//! Data-parallel training against one device (its own test binary: the flex generator is one
//! per process, and `cargo test` would run other tests' draws from it in between the runs'
//! initialisations).

use std::path::Path;

use burn::tensor::Device;
use morefusion_model::network::NetworkConfig;
use morefusion_train::checkpoint::NetworkFile;
use morefusion_train::trainer::{LATEST, train};

mod common;
use common::{config, dataset, losses, opts, weights};

#[test]
fn two_devices_give_the_weights_of_two_shards_accumulated_on_one() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("cy");
    dataset(&data);
    // Data-parallel over two devices (both flex here; CI has no GPU): the batch of 4 is split
    // 2 + 2 over two threads, checkpoints and the log are written as for one device. Dropout
    // is off: two threads on the one flex device would draw their masks from its one generator
    // in whatever order they run (GPUs have a generator each).
    let mut cfg = config(&data, 3, 1e-3);
    if let NetworkConfig::MoreFusion(c) = &mut cfg.network {
        c.pixel.dropout = Some(0.0);
        c.pixel.up_dropout = Some(0.0);
    }
    let two = tmp.path().join("two");
    let mut o = opts(&two, false, None);
    o.devices = vec![Device::flex(), Device::flex()];
    let s = train(&cfg, &o).unwrap();
    assert_eq!(s.end_iteration, 3);
    let l2 = losses(&two);
    assert_eq!(l2.len(), 3);
    assert!(l2.iter().all(|l| l.is_finite()), "{l2:?}");
    let two_file = NetworkFile::read(&two.join(LATEST)).unwrap();
    assert_eq!(two_file.header.iteration, 3);
    // The same batches on one device in two accumulated shards (`shards = 2`) must give the
    // same weights after 3 Adam steps, and the whole batch at once must not (batch norm
    // normalises per shard): the weights of the two runs agree to 1e-5 + 1e-4 x |w| (room for
    // another summation order; measured 2026-12-20 on flex: identical, largest difference 0),
    // while the unsharded run is off by more somewhere (measured: 6.0e-3). Planted: the
    // trainer giving the parallel step only its first device fails here (off by 5.9e-3).
    let mut sharded_cfg = cfg.clone();
    sharded_cfg.train.shards = 2;
    let one = tmp.path().join("one-sharded");
    train(&sharded_cfg, &opts(&one, false, None)).unwrap();
    let whole = tmp.path().join("one-whole");
    train(&cfg, &opts(&whole, false, None)).unwrap();
    let max_gap = |a: &Path| {
        let (wa, wb) = (
            weights(&NetworkFile::read(&a.join(LATEST)).unwrap()),
            weights(&two_file),
        );
        assert_eq!(wa.len(), wb.len());
        let (mut worst, mut largest) = ((0f32, String::new()), 0f32);
        // Parameters only: the batch-norm running statistics are folded differently (two
        // threads' updates averaged, two shards' applied one after the other).
        let params = wa
            .iter()
            .zip(&wb)
            .filter(|((name, _), _)| !name.contains("running_"));
        for ((name, a), (_, b)) in params {
            for (x, y) in a.iter().zip(b) {
                largest = largest.max((x - y).abs());
                let excess = (x - y).abs() - (1e-5 + 1e-4 * y.abs());
                if excess > worst.0 {
                    worst = (excess, name.clone());
                }
            }
        }
        eprintln!("{}: largest weight difference {largest:e}", a.display());
        worst
    };
    let (excess, name) = max_gap(&one);
    assert!(
        excess <= 0.0,
        "two devices vs two shards on one device: {name} off by {excess} beyond the tolerance"
    );
    let (excess, _) = max_gap(&whole);
    assert!(
        excess > 0.0,
        "the unsharded single-device run matches the two-device one: the test cannot tell"
    );
}
