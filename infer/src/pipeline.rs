//! The multi-view system of paper Figure 2, frame by frame: associate the detections with the
//! map's instances, integrate the frame into the map, estimate each tracked object's pose with
//! occupancy grids from the map, refine all of them jointly (ICC, ICP), and spawn CAD models
//! once hypotheses agree (CAD alignment). Spawned objects are then fixed and count as occupied
//! space for the others.

use std::collections::HashMap;
use std::time::Instant;

use burn::tensor::Device;
use morefusion_data::frame::Frame;
use morefusion_data::geometry::{OrganizedCloud as Cloud, Pose};
use morefusion_data::models::{GRID_DIM, ModelSet};
use morefusion_inputs::grids::{GridFrame, ObservedGrids};
use morefusion_predict::Predictor;
use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::association::{Association, Detection, associate, detections_from_labels};
use crate::cad_alignment::Hypotheses;
use crate::fusion::MultiInstanceMap;
use crate::refine::{Hypothesis, IccModels, Method, RefineConfig, refine_frame_with};

/// Where per-frame pose hypotheses come from.
pub enum PoseSource<'a> {
    /// The single-view network, with occupancy grids from the map.
    Network(&'a Predictor),
    /// The true poses disturbed by uniform noise of up to `translation` metres per axis and
    /// a rotation of `rotation_deg` about a random axis, fresh every frame: a stand-in
    /// estimator for testing the fusion, refinement and alignment stages.
    PerturbedTruth {
        /// Largest translation error per axis, metres.
        translation: f64,
        /// Rotation error, degrees.
        rotation_deg: f64,
        /// Seed of the noise.
        seed: u64,
    },
}

/// Settings of a run.
#[derive(Debug, Clone)]
pub struct PipelineConfig {
    /// Refinement of each frame's hypotheses (paper Fig. 9).
    pub refine: Method,
    /// ICC and ICP settings.
    pub refine_cfg: RefineConfig,
    /// Instances with fewer valid points in the frame get no hypothesis (the authors: 50).
    pub min_points: usize,
    /// Classes to estimate (the network's training classes; empty = all). Other objects are
    /// still tracked and mapped.
    pub classes: Vec<u32>,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        Self {
            refine: Method::IccIcp,
            refine_cfg: RefineConfig {
                icp_after_icc_iterations: Some(30),
                ..RefineConfig::default()
            },
            min_points: 50,
            classes: Vec::new(),
        }
    }
}

/// One object of a frame's output.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ObjectState {
    /// Map id of the instance.
    pub map_id: u32,
    /// Its class.
    pub class_id: u32,
    /// The dataset label it was detected as in this frame (0 if not seen).
    pub label: u16,
    /// Its pose: the spawned CAD model's, else the latest hypothesis.
    #[serde(rename = "T_cad2world", with = "morefusion_data::format::pose_rows")]
    pub world_pose: Pose,
    /// Whether its CAD model is spawned (paper §3.4).
    pub spawned: bool,
    /// Whether this frame produced a new hypothesis for it.
    pub updated: bool,
}

/// What one frame did.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FrameReport {
    /// Name of the frame.
    pub frame: String,
    /// Every instance of the map that has a pose, after this frame.
    pub objects: Vec<ObjectState>,
    /// Map ids of the instances this frame created.
    pub created: Vec<u32>,
    /// Map ids of the instances spawned in this frame.
    pub spawned_now: Vec<u32>,
    /// What went wrong or was skipped, for the user.
    pub warnings: Vec<String>,
    /// Seconds per stage: associate, integrate, estimate, refine, align.
    pub seconds: [f64; 5],
}

/// Names of the stages, in the order of [`FrameReport::seconds`].
pub const STAGES: [&str; 5] = ["associate", "integrate", "estimate", "refine", "align"];

/// The state of a run over a sequence.
pub struct Pipeline<'a> {
    /// The fused map.
    pub map: MultiInstanceMap,
    models: &'a ModelSet,
    source: PoseSource<'a>,
    cfg: PipelineConfig,
    hypotheses: HashMap<u32, Hypotheses>,
    /// Latest world pose per instance (spawned or hypothesised).
    latest: HashMap<u32, Pose>,
    /// The dataset label each instance was last matched to.
    pub last_label: HashMap<u32, u16>,
    icc_models: IccModels,
    device: Device,
    rng: ChaCha8Rng,
}

impl<'a> Pipeline<'a> {
    /// A run with an empty map, estimating with `source`.
    pub fn new(models: &'a ModelSet, source: PoseSource<'a>, cfg: PipelineConfig) -> Self {
        let seed = match &source {
            PoseSource::PerturbedTruth { seed, .. } => *seed,
            PoseSource::Network(_) => 0,
        };
        Self {
            map: MultiInstanceMap::new(),
            models,
            source,
            cfg,
            hypotheses: HashMap::new(),
            latest: HashMap::new(),
            last_label: HashMap::new(),
            icc_models: IccModels::default(),
            device: Device::flex().autodiff(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Starts from the ICC point sets of `icc_models` (built by an earlier run over the same
    /// models) instead of building each class's on first use.
    pub fn with_icc_models(mut self, icc_models: IccModels) -> Self {
        self.icc_models = icc_models;
        self
    }

    /// The ICC point sets built so far.
    pub fn icc_models(&self) -> &IccModels {
        &self.icc_models
    }

    /// Runs ICC (and its autodiff) on `device` instead of the CPU (`--device`); the network's
    /// device is the predictor's.
    pub fn with_device(mut self, device: &Device) -> Self {
        self.device = device.clone().autodiff();
        self
    }

    /// Whether world point `p` lies inside a spawned object other than `id`.
    /// The map grids of instance `id` in the camera of `cam_to_world`, in grid frame `gf`;
    /// voxels inside spawned objects other than `id` count as other objects' space.
    fn map_grids(&self, id: u32, gf: &GridFrame, cam_to_world: &Pose) -> ObservedGrids {
        // World -> CAD of every spawned object, once per query rather than once per voxel.
        let spawned: Vec<(u32, &morefusion_data::solid::SolidGrid, Pose)> = self
            .map
            .instances
            .iter()
            .filter_map(|inst| {
                let pose = inst.spawned?;
                let m = self.models.get(inst.class_id)?;
                Some((inst.id, m.solid_occupancy(), pose.inverse()))
            })
            .collect();
        let inside = |i: u32, p: &Point3<f64>| {
            spawned
                .iter()
                .any(|(sid, solid, to_cad)| *sid != i && solid.contains(&(to_cad * p)))
        };
        self.map.grids(id, gf, cam_to_world, &inside)
    }

    /// Processes one frame with its camera pose: the five stages of paper Figure 2, each
    /// timed into [`FrameReport::seconds`].
    pub fn process(&mut self, frame: &Frame, cam_to_world: &Pose) -> FrameReport {
        let mut seconds = [0.0; 5];
        let mut warnings = Vec::new();
        let cloud = frame.cloud();
        let mut timed = |stage: usize, t: Instant| seconds[stage] = t.elapsed().as_secs_f64();
        // 1. Association.
        let t = Instant::now();
        let (dets, assoc) = self.associate_frame(frame, &cloud, cam_to_world);
        timed(0, t);
        // 2. Integration.
        let t = Instant::now();
        self.map.integrate(&cloud, &assoc.labels, cam_to_world);
        timed(1, t);
        let created: Vec<u32> = assoc
            .ids
            .iter()
            .zip(&assoc.created)
            .filter_map(|(id, &c)| id.filter(|_| c))
            .collect();
        // 3. Single-view estimates of tracked, unspawned instances.
        let t = Instant::now();
        let hyps = self.estimate(
            frame,
            &cloud,
            cam_to_world,
            &dets,
            &assoc.ids,
            &mut warnings,
        );
        timed(2, t);
        // 4. Joint refinement with the map's grids.
        let t = Instant::now();
        let poses = self.refine_hypotheses(frame, cam_to_world, &hyps, &mut warnings);
        timed(3, t);
        // 5. CAD alignment in the world frame.
        let t = Instant::now();
        let (spawned_now, updated) = self.align(cam_to_world, &hyps, poses);
        timed(4, t);
        FrameReport {
            frame: frame.id.clone(),
            objects: self.objects(&updated),
            created,
            spawned_now,
            warnings,
            seconds,
        }
    }

    /// Stage 1: the frame's detections (label image -> instances of known classes; label
    /// values that are not objects, the bin, stay background) matched with the map.
    fn associate_frame(
        &mut self,
        frame: &Frame,
        cloud: &Cloud,
        cam_to_world: &Pose,
    ) -> (Vec<(u16, Detection)>, Association) {
        let dets: Vec<(u16, Detection)> = detections_from_labels(&frame.label, |l| {
            frame
                .instances
                .iter()
                .find(|i| i.id == l)
                .map(|i| i.class_id)
                .filter(|&c| c > 0)
        });
        let detections: Vec<Detection> = dets.iter().map(|(_, d)| d.clone()).collect();
        let models = self.models;
        let assoc = associate(
            &mut self.map,
            &detections,
            cloud,
            &frame.intrinsics,
            cam_to_world,
            |c| models.get(c).map(|m| m.pitch()),
        );
        (dets, assoc)
    }

    /// Stage 3: a pose hypothesis for each tracked, unspawned instance of the estimated
    /// classes with at least `min_points` valid points, keyed by map id.
    fn estimate(
        &mut self,
        frame: &Frame,
        cloud: &Cloud,
        cam_to_world: &Pose,
        dets: &[(u16, Detection)],
        ids: &[Option<u32>],
        warnings: &mut Vec<String>,
    ) -> Vec<(u32, Hypothesis)> {
        // The instances to estimate: map id, dataset label, class, index in the frame.
        let mut todo: Vec<(u32, u16, u32, usize)> = Vec::new();
        for ((label, det), id) in dets.iter().zip(ids) {
            let Some(id) = *id else { continue };
            self.last_label.insert(id, *label);
            if self.map.get(id).is_some_and(|i| i.spawned.is_some())
                || !(self.cfg.classes.is_empty() || self.cfg.classes.contains(&det.class_id))
            {
                continue;
            }
            let valid = det
                .pixels
                .iter()
                .filter(|&&i| cloud.get(i % frame.width(), i / frame.width()).is_some())
                .count();
            if valid < self.cfg.min_points {
                continue;
            }
            let Some(k) = frame.instances.iter().position(|i| i.id == *label) else {
                continue;
            };
            todo.push((id, *label, det.class_id, k));
        }
        let poses = self.hypotheses_of(frame, cloud, cam_to_world, &todo, warnings);
        todo.iter()
            .zip(poses)
            .filter_map(|(&(id, label, class_id, _), pose)| {
                let hypothesis = Hypothesis {
                    instance_id: label,
                    class_id,
                    pose: pose?,
                };
                Some((id, hypothesis))
            })
            .collect()
    }

    /// The pose source's estimates of the instances `todo` (map id, label, class, index in
    /// the frame), in their order: the network's in batches (`None` with a warning where it
    /// gives none), or the perturbed truth.
    fn hypotheses_of(
        &mut self,
        frame: &Frame,
        cloud: &Cloud,
        cam_to_world: &Pose,
        todo: &[(u32, u16, u32, usize)],
        warnings: &mut Vec<String>,
    ) -> Vec<Option<Pose>> {
        match &self.source {
            PoseSource::Network(p) => {
                let this = &*self;
                let ks: Vec<usize> = todo.iter().map(|t| t.3).collect();
                let grids =
                    |slot: usize, gf: &GridFrame| this.map_grids(todo[slot].0, gf, cam_to_world);
                p.predict_many_with_grids(frame, cloud, &ks, &grids)
                    .into_iter()
                    .zip(todo)
                    .map(|(r, &(id, ..))| match r {
                        Ok((pose, _)) => Some(pose),
                        Err(e) => {
                            warnings.push(format!("instance {id}: no estimate ({e})"));
                            None
                        }
                    })
                    .collect()
            }
            PoseSource::PerturbedTruth {
                translation,
                rotation_deg,
                ..
            } => {
                let (tr, rd) = (*translation, *rotation_deg);
                todo.iter()
                    .map(|&(.., k)| {
                        let truth = frame.instances[k].cad_to_cam;
                        Some(crate::refine::perturb(&truth, tr, rd, &mut self.rng))
                    })
                    .collect()
            }
        }
    }

    /// Stage 4: the hypotheses refined jointly (ICC with the map's grids, ICP), in their order.
    fn refine_hypotheses(
        &mut self,
        frame: &Frame,
        cam_to_world: &Pose,
        hyps: &[(u32, Hypothesis)],
        warnings: &mut Vec<String>,
    ) -> Vec<Pose> {
        let plain: Vec<Hypothesis> = hyps.iter().map(|(_, h)| *h).collect();
        let ids: HashMap<u16, u32> = hyps.iter().map(|(id, h)| (h.instance_id, *id)).collect();
        let mut icc_models = std::mem::take(&mut self.icc_models);
        let (poses, w) = {
            let this = &*self;
            let grids = |h: &Hypothesis| {
                let id = *ids.get(&h.instance_id)?;
                let gf = this.map.grid_frame(id, cam_to_world, GRID_DIM)?;
                Some((gf, this.map_grids(id, &gf, cam_to_world)))
            };
            refine_frame_with(
                frame,
                &plain,
                this.models,
                &mut icc_models,
                this.cfg.refine,
                &this.cfg.refine_cfg,
                &this.device,
                Some(&grids),
            )
        };
        self.icc_models = icc_models;
        warnings.extend(w);
        poses
    }

    /// Stage 5, CAD alignment (paper §3.4): each refined pose into the world and its
    /// instance's hypotheses; an instance whose hypotheses agree is spawned. Returns the map
    /// ids spawned now and those updated.
    fn align(
        &mut self,
        cam_to_world: &Pose,
        hyps: &[(u32, Hypothesis)],
        poses: Vec<Pose>,
    ) -> (Vec<u32>, Vec<u32>) {
        let mut spawned_now = Vec::new();
        let mut updated = Vec::new();
        for ((id, h), pose) in hyps.iter().zip(poses) {
            let world = cam_to_world * pose;
            self.latest.insert(*id, world);
            updated.push(*id);
            let Some(m) = self.models.get(h.class_id) else {
                continue;
            };
            let spawn =
                self.hypotheses
                    .entry(*id)
                    .or_default()
                    .add(world, &m.points, m.class.symmetric);
            if let Some(p) = spawn
                && let Some(inst) = self.map.get_mut(*id)
            {
                inst.spawned = Some(p);
                self.latest.insert(*id, p);
                spawned_now.push(*id);
            }
        }
        (spawned_now, updated)
    }

    /// Every instance of the map that has a pose: its spawned model's, else its latest
    /// hypothesis.
    fn objects(&self, updated: &[u32]) -> Vec<ObjectState> {
        self.map
            .instances
            .iter()
            .filter_map(|inst| {
                let pose = inst
                    .spawned
                    .or_else(|| self.latest.get(&inst.id).copied())?;
                Some(ObjectState {
                    map_id: inst.id,
                    class_id: inst.class_id,
                    label: *self.last_label.get(&inst.id).unwrap_or(&0),
                    world_pose: pose,
                    spawned: inst.spawned.is_some(),
                    updated: updated.contains(&inst.id),
                })
            })
            .collect()
    }
}
