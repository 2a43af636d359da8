//! A seed gives the same initial weights whatever happens after `init` (its own test binary:
//! the flex generator is one per process, and `cargo test` runs a binary's tests on threads
//! that would draw from it in between).

use burn::module::Module;
use burn::tensor::Device;
use morefusion_model::network::NetworkConfig;
use morefusion_model::params::named_values;

#[test]
fn a_seed_gives_the_same_weights_whatever_the_generator_draws_after_init() {
    // Burn would draw lazy parameters at their first read: a reseeding (the trainer seeds
    // each shard's dropout) or a move to another device between init and first use would
    // then change the initial weights.
    let device = Device::flex();
    device.seed(3);
    let a = named_values(&NetworkConfig::tiny().init(&device));
    device.seed(3);
    let b = NetworkConfig::tiny().init(&device);
    device.seed(99);
    let _ = burn::tensor::Tensor::<1>::random([100], burn::tensor::Distribution::Default, &device);
    let b = named_values(&b.to_device(&Device::flex().autodiff()));
    assert_eq!(a.len(), b.len());
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert_eq!(x, y, "{name}");
    }
}
