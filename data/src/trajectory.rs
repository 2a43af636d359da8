//! Camera trajectories around a pile (paper §4; notes §4): keyframe eyes at a fixed distance
//! from the bin centre and 45-90 degrees elevation, keyframe look-at targets inside the pile,
//! both interpolated smoothly (Catmull-Rom) to the frames of a scene.

use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};

/// Trajectory settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrajectoryConfig {
    /// Eye distance from the bin centre, metres.
    pub distance: f64,
    /// Elevation range of the eye above the horizontal, degrees.
    pub elevation_deg: [f64; 2],
    /// Number of keyframes the smooth path goes through.
    pub keyframes: usize,
    /// Largest azimuth change between consecutive keyframes, degrees.
    pub max_azimuth_step_deg: f64,
    /// The box the keyframe look-at points are drawn in.
    #[serde(skip_serializing_if = "LookAtBox::is_default")]
    pub look_at: LookAtBox,
}

/// Where keyframe look-at points are drawn (uniformly in a box).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LookAtBox {
    /// The box of the objects' centres (ours): every view is aimed into the pile. README
    /// "Generator: look-at box" has the measured difference.
    #[default]
    ObjectCentres,
    /// The box of all bodies, bin walls and objects' full extents (the authors', notes §4).
    AllBodies,
}

impl LookAtBox {
    fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// The farthest the camera may be from the bin centre, metres: well inside the translations a
/// generated `meta.json` may hold (`format::MAX_TRANSLATION_M`).
pub const MAX_DISTANCE_M: f64 = 20.0;
/// The most keyframes of a camera path.
pub const MAX_KEYFRAMES: usize = 10_000;

impl Default for TrajectoryConfig {
    fn default() -> Self {
        Self {
            distance: 1.0,
            elevation_deg: [45.0, 90.0],
            keyframes: 5,
            max_azimuth_step_deg: 90.0,
            look_at: LookAtBox::ObjectCentres,
        }
    }
}

impl TrajectoryConfig {
    /// Checks the values a type cannot express; the message names the key.
    pub fn validate(&self) -> Result<()> {
        let [lo, hi] = self.elevation_deg;
        if !(self.distance > 0.0
            && self.keyframes >= 2
            && (0.0..=90.0).contains(&lo)
            && lo <= hi
            && hi <= 90.0)
        {
            return Err(DataError::invalid(format!(
                "trajectory {self:?}: expected distance > 0, keyframes >= 2 and 0 <= elevation min <= max <= 90"
            )));
        }
        if self.distance.is_nan() || self.distance > MAX_DISTANCE_M {
            return Err(DataError::invalid(format!(
                "[trajectory] distance = {}: expected at most {MAX_DISTANCE_M} m (the camera \
                 must stay within the translations a dataset may hold)",
                self.distance
            )));
        }
        if self.keyframes > MAX_KEYFRAMES {
            return Err(DataError::invalid(format!(
                "[trajectory] keyframes = {}: expected 2..={MAX_KEYFRAMES}",
                self.keyframes
            )));
        }
        let step = self.max_azimuth_step_deg;
        if !(step > 0.0 && step <= 360.0) {
            return Err(DataError::invalid(format!(
                "[trajectory] max_azimuth_step_deg = {step}: expected degrees in (0, 360]"
            )));
        }
        Ok(())
    }
}
