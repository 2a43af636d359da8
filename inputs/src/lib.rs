//! `morefusion-inputs`: what the network is given for one instance of a frame, built from the
//! readers and geometry of `morefusion-data` and still free of Burn.
//!
//! The masked, resized crop ([`crop`]), the sampled points with their pixels and the target's
//! grid frame ([`sample`]), the occupancy grids of its surroundings and the training mixture of
//! occupancy cases ([`grids`]), and the colour / depth / mask augmentation ([`augment`]).

pub mod augment;
pub mod crop;
pub mod grids;
pub mod sample;
