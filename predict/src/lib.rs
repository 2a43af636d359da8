//! Single-view inference: every target instance of a frame through the network, the pose of
//! the most confident point (paper §3.2.2) per instance; [`network_file`]: the checkpoint and
//! model file format.

pub mod error;
pub mod network_file;

pub use error::{NetworkFileError, PredictError};

use std::sync::Arc;

use burn::module::Module;
use burn::tensor::Device;
use morefusion_data::frame::Frame;
use morefusion_data::geometry::Pose;
use morefusion_data::geometry::quat_to_wxyz;
use morefusion_data::models::ModelSet;
use morefusion_inputs::grids::{GridFrame, ObservedGrids, OccupancyCase, occupancy_input};
use morefusion_inputs::sample::Sample;
use morefusion_inputs::sample::{Extracted, Mode, SampleConfig, extract_sample};
use morefusion_model::heads::{FitTranslation, PoseOutput};
use morefusion_model::input::{FlatSample, OCCUPANCY_CHANNELS, PoseBatch, RGB_MEAN, RGB_STD};
use morefusion_model::network::PoseNet;
use nalgebra::{Quaternion, Translation3, UnitQuaternion};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The network's pose of one instance.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Prediction {
    /// Instance id of the target in the label image.
    pub instance_id: u16,
    /// Class id of the estimate.
    pub class_id: u32,
    /// `T_cad2cam`, camera frame, metres.
    #[serde(with = "morefusion_data::format::pose_rows")]
    pub pose: Pose,
    /// Confidence of the chosen point, in (0, 1).
    pub confidence: f32,
}

/// What happened to one target instance of a frame.
#[derive(Debug, Clone)]
pub enum Outcome {
    /// The network's pose.
    Predicted(Prediction),
    /// Not enough valid points (or similar): no estimate, a missed detection in evaluation.
    Skipped {
        /// Instance id of the target in the label image.
        instance_id: u16,
        /// Why there is no estimate.
        reason: String,
    },
}

/// Where the translation of a fitted (coordinate-head, asymmetric) pose comes from.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum TranslationSource {
    /// The network's own choice (`FIT_TRANSLATION` of MoreFusion / DenseFusion\*).
    #[default]
    Network,
    /// This one instead (for comparisons on one checkpoint).
    Set(FitTranslation),
}

impl TranslationSource {
    /// Applies the choice to a network output.
    pub fn apply(self, out: &mut PoseOutput) {
        if let Self::Set(choice) = self {
            out.fit_translation = choice;
        }
    }
}

/// A network ready for inference with its sample settings.
pub struct Predictor {
    net: PoseNet,
    device: Device,
    /// Crop, points and grid settings the network was trained with.
    pub sample: SampleConfig,
    /// The occupancy the network is given (the validation case by default: observed).
    pub case: OccupancyCase,
    models: Arc<ModelSet>,
    /// Instances per forward pass.
    pub max_batch: usize,
    /// The translation of fitted poses (the network's choice by default).
    pub translation: TranslationSource,
}

impl Predictor {
    /// `net` may live on an autodiff device; inference runs on a validation snapshot.
    pub fn new(
        net: &PoseNet,
        device: Device,
        sample: SampleConfig,
        case: OccupancyCase,
        models: Arc<ModelSet>,
    ) -> Self {
        let sample = SampleConfig {
            full_grids: case.needs_full(),
            ..sample
        };
        Self {
            net: net.valid(),
            device,
            sample,
            case,
            models,
            max_batch: 16,
            translation: TranslationSource::Network,
        }
    }

    /// The object models (classes, pitches, evaluation points).
    pub fn models(&self) -> &ModelSet {
        &self.models
    }

    /// Flattened network inputs of instance `k` of `frame`, or why there are none. `observed`
    /// replaces the single-view occupancy grids (e.g. by grids from a fused map), given the
    /// sample's grid frame.
    fn input(
        &self,
        frame: &Frame,
        cloud: &morefusion_data::geometry::OrganizedCloud,
        k: usize,
        observed: Option<&(dyn Fn(&GridFrame) -> ObservedGrids + Sync)>,
    ) -> Result<FlatSample, PredictError> {
        let extracted = extract_sample(frame, cloud, k, &self.models, &self.sample, Mode::Eval)?;
        let mut sample = match extracted {
            Extracted::Sample(s) => s,
            Extracted::Skipped(reason) => return Err(PredictError::NoSample(reason)),
        };
        if let Some(f) = observed {
            sample.observed = f(&sample.grid);
        }
        let case = if self.case.needs_full() && sample.full.is_none() {
            OccupancyCase::EmptyNontarget
        } else {
            self.case
        };
        // Evaluation cases draw nothing at random; the stream only satisfies the signature.
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let occ = occupancy_input(&sample.observed, sample.full.as_ref(), case, &mut rng)?;
        let symmetric = self
            .models
            .get(sample.class_id)
            .is_some_and(|m| m.class.symmetric);
        Ok(flat_sample(
            &sample,
            [&occ.self_, &occ.other, &occ.free],
            &[[0.0; 3]],
            symmetric,
        ))
    }

    /// Runs the network on every object instance of `frame`, in label order. Instances of a
    /// class the models do not have come back as [`Outcome::Skipped`] saying so.
    pub fn predict_frame(&self, frame: &Frame) -> Vec<Outcome> {
        let cloud = frame.cloud();
        let mut outcomes = Vec::new();
        let targets: Vec<usize> = (0..frame.instances.len())
            .filter(|&k| {
                let inst = &frame.instances[k];
                let known = self.models.get(inst.class_id).is_some();
                if inst.class_id > 0 && !known {
                    outcomes.push(Outcome::Skipped {
                        instance_id: inst.id,
                        reason: PredictError::UnknownClass(inst.class_id).to_string(),
                    });
                }
                inst.class_id > 0 && known
            })
            .collect();
        let inputs: Vec<(usize, Result<FlatSample, PredictError>)> = targets
            .par_iter()
            .map(|&k| (k, self.input(frame, &cloud, k, None)))
            .collect();
        let mut ready: Vec<(u16, u32, FlatSample)> = Vec::new();
        for (k, r) in inputs {
            let inst = &frame.instances[k];
            match r {
                Ok(s) => ready.push((inst.id, inst.class_id, s)),
                Err(e) => outcomes.push(Outcome::Skipped {
                    instance_id: inst.id,
                    reason: e.to_string(),
                }),
            }
        }
        for chunk in ready.chunks(self.max_batch.max(1)) {
            let items: Vec<FlatSample> = chunk.iter().map(|(_, _, s)| s.clone()).collect();
            match self.run(&items) {
                Ok(poses) => {
                    for ((id, class_id, _), (pose, confidence)) in chunk.iter().zip(poses) {
                        outcomes.push(Outcome::Predicted(Prediction {
                            instance_id: *id,
                            class_id: *class_id,
                            pose,
                            confidence,
                        }));
                    }
                }
                Err(e) => {
                    let reason = e.to_string();
                    for (id, _, _) in chunk {
                        outcomes.push(Outcome::Skipped {
                            instance_id: *id,
                            reason: reason.clone(),
                        });
                    }
                }
            }
        }
        outcomes.sort_by_key(|o| match o {
            Outcome::Predicted(p) => p.instance_id,
            Outcome::Skipped { instance_id, .. } => *instance_id,
        });
        outcomes
    }

    /// The pose of instance `k` of `frame` with the occupancy grids `observed` gives for the
    /// sample's grid frame (the multi-view system's grids from the fused map).
    pub fn predict_with_grids(
        &self,
        frame: &Frame,
        cloud: &morefusion_data::geometry::OrganizedCloud,
        k: usize,
        observed: &(dyn Fn(&GridFrame) -> ObservedGrids + Sync),
    ) -> Result<(Pose, f32), PredictError> {
        let item = self.input(frame, cloud, k, Some(observed))?;
        self.run(std::slice::from_ref(&item))?
            .pop()
            .ok_or(PredictError::NoOutput)
    }

    /// [`Self::predict_with_grids`] of several instances `ks` of `frame` at once: their inputs
    /// built in parallel (`observed(slot, grid frame)` gives the grids of instance `ks[slot]`),
    /// then run in
    /// batches of [`Self::max_batch`]; one result per instance, in the order of `ks`.
    pub fn predict_many_with_grids(
        &self,
        frame: &Frame,
        cloud: &morefusion_data::geometry::OrganizedCloud,
        ks: &[usize],
        observed: &(dyn Fn(usize, &GridFrame) -> ObservedGrids + Sync),
    ) -> Vec<Result<(Pose, f32), PredictError>> {
        let inputs: Vec<Result<FlatSample, PredictError>> = ks
            .par_iter()
            .enumerate()
            .map(|(slot, &k)| {
                self.input(frame, cloud, k, Some(&|gf: &GridFrame| observed(slot, gf)))
            })
            .collect();
        // The samples move out once; each slot keeps its error or waits for its pose.
        let mut slots = Vec::new();
        let mut samples = Vec::new();
        let mut out: Vec<Result<(Pose, f32), PredictError>> = Vec::with_capacity(ks.len());
        for (slot, r) in inputs.into_iter().enumerate() {
            match r {
                Ok(s) => {
                    slots.push(slot);
                    samples.push(s);
                    out.push(Err(PredictError::NoOutput));
                }
                Err(e) => out.push(Err(e)),
            }
        }
        let batch = self.max_batch.max(1);
        for (chunk, items) in slots.chunks(batch).zip(samples.chunks(batch)) {
            match self.run(items) {
                Ok(poses) => {
                    for (&slot, pose) in chunk.iter().zip(poses) {
                        out[slot] = Ok(pose);
                    }
                }
                Err(e) => {
                    let reason = e.to_string();
                    for &slot in chunk {
                        out[slot] = Err(PredictError::Batch(reason.clone()));
                    }
                }
            }
        }
        out
    }

    /// Poses of stacked items ([`output_poses`], with [`Self::translation`]).
    pub fn run(&self, items: &[FlatSample]) -> Result<Vec<(Pose, f32)>, PredictError> {
        let batch = PoseBatch::stack(items, self.sample.crop, self.sample.grid_dim, &self.device)?;
        let mut out = self.net.forward(&batch);
        self.translation.apply(&mut out);
        Ok(output_poses(&out, &batch))
    }
}

/// Flattens a dataset sample into the network's input arrays: the crop normalised with
/// [`RGB_MEAN`] / [`RGB_STD`] in channel-major order, `occupancy` the `[self, other, free]` grids
/// (the unknown channel derived: none of the three), `model_points` the CAD points for the loss.
pub fn flat_sample(
    s: &Sample,
    occupancy: [&[bool]; 3],
    model_points: &[[f32; 3]],
    symmetric: bool,
) -> FlatSample {
    let n = s.crop.size * s.crop.size;
    let mut rgb = vec![0f32; 3 * n];
    for c in 0..3 {
        for i in 0..n {
            rgb[c * n + i] = (s.crop.rgb[i * 3 + c] as f32 / 255.0 - RGB_MEAN[c]) / RGB_STD[c];
        }
    }
    let g = occupancy[0].len();
    let mut occ = vec![0f32; OCCUPANCY_CHANNELS * g];
    for i in 0..g {
        let (a, b, c) = (occupancy[0][i], occupancy[1][i], occupancy[2][i]);
        occ[i] = a as u8 as f32;
        occ[g + i] = b as u8 as f32;
        occ[2 * g + i] = c as u8 as f32;
        occ[3 * g + i] = (!(a || b || c)) as u8 as f32;
    }
    let q = quat_to_wxyz(&s.pose.rotation);
    let t = s.pose.translation.vector;
    FlatSample {
        rgb,
        pixels: s.pixels.iter().map(|&p| p as i64).collect(),
        points: s.points.iter().flatten().copied().collect(),
        origin: s.grid.origin.map(|v| v as f32),
        pitch: s.grid.pitch as f32,
        class_id: s.class_id as i64,
        occupancy: occ,
        quaternion: q.map(|v| v as f32),
        translation: [t.x as f32, t.y as f32, t.z as f32],
        model_points: model_points.iter().flatten().copied().collect(),
        symmetric: symmetric as u8 as f32,
    }
}

/// A pose from a (possibly unnormalised) quaternion (w, x, y, z) and a translation.
pub fn pose_from_wxyz(q: [f64; 4], t: [f64; 3]) -> Pose {
    let q = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
    Pose::from_parts(Translation3::new(t[0], t[1], t[2]), q)
}

/// A pose from a row-major 3x3 rotation matrix (the heads' output; re-orthonormalised in
/// f64 against float round-off) and a translation.
pub fn pose_from_matrix(m: &[f32], t: [f64; 3]) -> Pose {
    let m = nalgebra::Matrix3::from_row_slice(&m.iter().map(|&v| f64::from(v)).collect::<Vec<_>>());
    pose_from_rotation(&m, t)
}

/// A pose from a rotation matrix, re-orthonormalised in f64, and a translation.
pub fn pose_from_rotation(m: &nalgebra::Matrix3<f64>, t: [f64; 3]) -> Pose {
    let r = nalgebra::Rotation3::from_matrix_eps(m, 1e-12, 100, nalgebra::Rotation3::identity());
    Pose::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// The pose of every sample of a network output ([`PoseOutput::estimates`]: the rotation of
/// the rigid fit of the coordinates where the network has the coordinate head and the class is
/// asymmetric, else the most confident point's; the translation the most confident point's,
/// or the fit's as the network's `fit_translation` says) with its confidence.
pub fn output_poses(out: &PoseOutput, batch: &PoseBatch) -> Vec<(Pose, f32)> {
    out.estimates(&batch.points, &batch.symmetric)
        .into_iter()
        .map(|e| {
            let t = e.translation;
            (
                pose_from_rotation(&e.rotation, [t.x, t.y, t.z]),
                e.confidence,
            )
        })
        .collect()
}

/// The pose of every sample of `batch` (see [`output_poses`]).
pub fn best_poses(net: &PoseNet, batch: &PoseBatch) -> Vec<(Pose, f32)> {
    output_poses(&net.forward(batch), batch)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Tensor;

    /// `Network` keeps each network's choice; `Set` replaces it whatever it was.
    #[test]
    fn translation_source_overrides_the_networks_choice_only_when_asked() {
        let device = Device::flex();
        let output = |choice| PoseOutput {
            rotation: Tensor::<4>::zeros([1, 2, 3, 3], &device),
            translation: Tensor::<3>::zeros([1, 2, 3], &device),
            confidence: Tensor::<2>::zeros([1, 2], &device),
            coordinates: None,
            fit_translation: choice,
        };
        let choices = [
            FitTranslation::BestPoint,
            FitTranslation::Fit,
            FitTranslation::FitWithin(0.01),
        ];
        for network in choices {
            let mut out = output(network);
            TranslationSource::Network.apply(&mut out);
            assert_eq!(out.fit_translation, network);
            for set in choices {
                let mut out = output(network);
                TranslationSource::Set(set).apply(&mut out);
                assert_eq!(out.fit_translation, set, "{set:?} on {network:?}");
            }
        }
        assert_eq!(TranslationSource::default(), TranslationSource::Network);
    }
}
