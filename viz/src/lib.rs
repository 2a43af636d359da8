//! `morefusion-viz`: pictures for people: colour maps, pose axes and overlays, contact sheets of
//! frames and samples, model sheets ([`visualize`]) and line charts ([`plot`], plotters with an
//! embedded typeface).

pub mod plot;
pub mod reconstruction;
pub mod scene3d;
pub mod visualize;
