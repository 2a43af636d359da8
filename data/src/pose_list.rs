//! Lists of estimated poses that `morefusion refine` reads: eval's `results.json` (one row per
//! target instance, with its instance id) or a BOP results CSV (class-level rows, no instance).

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::json;

use crate::bop::read_results_csv;
use crate::error::{DataError, Result};
use crate::geometry::{Pose, pose_from_rows};

/// One input pose: a row of eval's `results.json` or of a BOP results CSV.
#[derive(Debug, Clone)]
pub struct PoseRow {
    /// Scene of the image.
    pub scene: u32,
    /// Image id within the scene.
    pub image: u32,
    /// Absent in BOP results: the refiner assigns the nearest labelled instance of the class.
    pub instance_id: Option<u16>,
    /// Class of the pose.
    pub class_id: u32,
    /// Absent for a missed detection of `results.json`.
    pub pose: Option<Pose>,
    /// Confidence of the estimate.
    pub score: f64,
    /// Seconds for the image (BOP), -1 when unknown.
    pub time: f64,
    /// The JSON row as read (kept in a JSON output); `{}` for CSV rows.
    pub json: serde_json::Value,
}

/// Whether `path` names a BOP results CSV (by its extension).
pub fn is_csv(path: &Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
}

/// Reads a BOP results CSV (by its `.csv` extension) or eval's `results.json`; a row without
/// its ids or with a pose that is not rigid is an error naming the file and the row.
pub fn read_pose_rows(path: &Path) -> Result<Vec<PoseRow>> {
    if is_csv(path) {
        return Ok(read_results_csv(path)?
            .into_iter()
            .map(|r| PoseRow {
                scene: r.scene_id,
                image: r.im_id,
                instance_id: None,
                class_id: r.obj_id,
                pose: Some(r.pose),
                score: r.score,
                time: r.time,
                json: json!({}),
            })
            .collect());
    }
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let rows: Vec<serde_json::Value> = serde_json::from_str(&text).map_err(|e| {
        DataError::format(
            path,
            format!(
                "expected a JSON list of poses (eval's results.json) or a BOP results .csv: {e}"
            ),
        )
    })?;
    let rows: Vec<PoseRow> = rows
        .into_iter()
        .enumerate()
        .map(|(i, r)| {
            let field = |k: &str| {
                r[k].as_u64().ok_or_else(|| {
                    DataError::format(path, format!("row {i}: `{k}` missing or not a number"))
                })
            };
            let pose = match r.get("prediction").filter(|p| !p.is_null()) {
                None => None,
                Some(pred) => {
                    let rows4: [[f64; 4]; 4] =
                        serde_json::from_value(pred.clone()).map_err(|e| {
                            DataError::format(path, format!("row {i}: prediction: {e}"))
                        })?;
                    Some(
                        pose_from_rows(&rows4)
                            .map_err(|e| DataError::format(path, format!("row {i}: {e}")))?,
                    )
                }
            };
            Ok(PoseRow {
                scene: field("scene_id")? as u32,
                image: field("image_id")? as u32,
                instance_id: Some(field("instance_id")? as u16),
                class_id: field("class_id")? as u32,
                pose,
                score: r["confidence"].as_f64().unwrap_or(1.0),
                time: r["image_seconds"].as_f64().unwrap_or(-1.0),
                json: r,
            })
        })
        .collect::<Result<_>>()?;
    unique_instances(path, &rows)?;
    Ok(rows)
}

/// Refuses an instance listed twice (the same scene, image and instance id): both copies would
/// be refined together, each colliding with the other.
fn unique_instances(path: &Path, rows: &[PoseRow]) -> Result<()> {
    let mut first: BTreeMap<(u32, u32, u16), usize> = BTreeMap::new();
    for (i, r) in rows.iter().enumerate() {
        let Some(id) = r.instance_id else { continue };
        if let Some(j) = first.insert((r.scene, r.image, id), i) {
            return Err(DataError::format(
                path,
                format!(
                    "rows {j} and {i} are both instance {id} of scene {} image {}: expected each \
                     instance once",
                    r.scene, r.image
                ),
            ));
        }
    }
    Ok(())
}

/// Indices of the rows with a pose, by `(scene, image)`, in frame order.
pub fn rows_by_frame(rows: &[PoseRow]) -> BTreeMap<(u32, u32), Vec<usize>> {
    let mut frames: BTreeMap<(u32, u32), Vec<usize>> = BTreeMap::new();
    for (k, r) in rows.iter().enumerate() {
        if r.pose.is_some() {
            frames.entry((r.scene, r.image)).or_default().push(k);
        }
    }
    frames
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The third probe: `refine --poses` with one instance listed twice refined both copies
    /// together.
    #[test]
    fn an_instance_listed_twice_is_refused_naming_both_rows() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("results.json");
        let eye = "[[1,0,0,0.1],[0,1,0,0],[0,0,1,0.5],[0,0,0,1]]";
        let row = |inst: u32| {
            format!(
                r#"{{"scene_id":1,"image_id":2,"instance_id":{inst},"class_id":5,"prediction":{eye}}}"#
            )
        };
        std::fs::write(&p, format!("[{},{},{}]", row(3), row(4), row(3))).unwrap();
        let e = read_pose_rows(&p).unwrap_err().to_string();
        assert!(
            e.contains("rows 0 and 2") && e.contains("instance 3 of scene 1 image 2"),
            "{e}"
        );
        std::fs::write(&p, format!("[{},{}]", row(3), row(4))).unwrap();
        assert_eq!(read_pose_rows(&p).unwrap().len(), 2);
    }

    #[test]
    fn reads_results_json_rows_and_names_the_row_at_fault() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("results.json");
        let eye = "[[1,0,0,0.1],[0,1,0,0],[0,0,1,0.5],[0,0,0,1]]";
        std::fs::write(
            &p,
            format!(
                r#"[{{"scene_id":1,"image_id":2,"instance_id":3,"class_id":5,"prediction":{eye}}},
                   {{"scene_id":1,"image_id":2,"instance_id":4,"class_id":5,"prediction":null}},
                   {{"scene_id":0,"image_id":0,"instance_id":1,"class_id":2,"prediction":{eye}}}]"#
            ),
        )
        .unwrap();
        let rows = read_pose_rows(&p).unwrap();
        assert_eq!(rows.len(), 3);
        assert_eq!(
            (rows[0].scene, rows[0].image, rows[0].instance_id),
            (1, 2, Some(3))
        );
        assert!((rows[0].pose.unwrap().translation.vector.x - 0.1).abs() < 1e-12);
        assert!(rows[1].pose.is_none());
        // Missed detections are not refined; frames in order.
        let by_frame: Vec<_> = rows_by_frame(&rows).into_iter().collect();
        assert_eq!(by_frame, vec![((0, 0), vec![2]), ((1, 2), vec![0])]);

        std::fs::write(&p, r#"[{"scene_id":1,"image_id":2,"class_id":5}]"#).unwrap();
        let e = read_pose_rows(&p).unwrap_err().to_string();
        assert!(
            e.contains("results.json") && e.contains("row 0") && e.contains("instance_id"),
            "{e}"
        );
    }
}
