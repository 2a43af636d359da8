//! `metrics.jsonl`, the training log of a run folder: one JSON row per step and per validation,
//! appended as training goes, cut back to the checkpoint's iteration on resume.

use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::RunError;

/// One line of `metrics.jsonl`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum LogRow {
    /// A training step.
    Train {
        /// Iterations done, this one included.
        iteration: usize,
        /// Epochs done (fractional).
        epoch: f64,
        /// The step's loss.
        loss: f64,
        /// Mean ADD(-S) of the most confident point over the batch, metres.
        add_or_add_s: f64,
        /// Training samples per second of this step.
        samples_per_s: f64,
        /// Whether symmetric classes used the ADD-S loss (after the warm-up).
        symmetric_loss: bool,
        /// The learning rate of this step (absent in logs written before it was recorded).
        #[serde(default)]
        lr: f64,
    },
    /// A validation.
    Val {
        /// Iterations done when it ran.
        iteration: usize,
        /// Epochs done (fractional).
        epoch: f64,
        /// Class-mean ADD(-S) AUC in [0, 1].
        auc: f64,
        /// Class-mean ADD-S AUC.
        auc_add_s: f64,
        /// Instances validated.
        instances: usize,
        /// Of them, instances without a pose.
        missed: usize,
        /// The class mean of the asymmetric classes' median rotation errors, degrees (absent
        /// in logs written before it was recorded, or without asymmetric classes).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        rotation_median_deg: Option<f64>,
    },
}

impl LogRow {
    /// The iteration the row was logged at.
    pub fn iteration(&self) -> usize {
        match self {
            Self::Train { iteration, .. } | Self::Val { iteration, .. } => *iteration,
        }
    }
}

pub(crate) fn append_rows(path: &Path, rows: &[LogRow]) -> Result<(), RunError> {
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(RunError::io(path))?;
    for r in rows {
        let line = serde_json::to_string(r)?;
        writeln!(f, "{line}").map_err(RunError::io(path))?;
    }
    Ok(())
}

/// Reads a metrics log (lines that do not parse are reported).
pub fn read_log(path: &Path) -> Result<Vec<LogRow>, RunError> {
    let text = std::fs::read_to_string(path).map_err(RunError::io(path))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|error| RunError::LogLine {
                path: path.to_path_buf(),
                line: i + 1,
                error,
            })
        })
        .collect()
}

/// Keeps only the log rows up to `iteration` (used on resume: later rows were not checkpointed).
pub(crate) fn truncate_log(path: &Path, iteration: usize) -> Result<(), RunError> {
    if !path.exists() {
        return Ok(());
    }
    // A partly written last line (a kill mid-write) is dropped with the later rows.
    let text = std::fs::read_to_string(path).map_err(RunError::io(path))?;
    let mut keep = String::new();
    for line in text.lines() {
        if let Ok(row) = serde_json::from_str::<LogRow>(line)
            && row.iteration() <= iteration
        {
            keep.push_str(line);
            keep.push('\n');
        }
    }
    Ok(crate::checkpoint::write_atomic(path, keep.as_bytes())?)
}
