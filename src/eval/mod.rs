//! Evaluation of a predicted `StructuredModel` against ground truth, in the units of the
//! paper's tables (section 4.1, following AirPlanes): geometry (Chamfer, F-score), planar
//! quality on the 20 largest GT planes, segmentation (VOI, RI, SC) and topology F-scores. This
//! file holds the parameters, the `Metrics` that `metrics.json` serializes and the function
//! that runs the stages in order; each stage is its own file (`sampling`, `geometry`, `planar`,
//! `segmentation`, `topology`, with the searches in `nearest`) and `report` formats tables. The protocol is written down in
//! docs/METRICS.md. Reconstruction (init, train, assemble) is not called from here: `bench`
//! drives it and hands the resulting model to `evaluate_ground_truth`.

pub mod geometry;
pub mod nearest;
pub mod planar;
pub mod plane_errors;
pub mod report;
pub mod sampling;
pub mod segmentation;
pub mod topology;
pub mod truth;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::io::{self, IoError};
use crate::model::mesh::PlaneMesh;
use crate::model::{ModelError, StructuredModel};
use crate::scene::GroundTruth;

pub use topology::{MatchCounts, TopologyScores};
pub use truth::Truth;

/// The protocol's knobs; `Default` is the paper's (AirPlanes') protocol.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalParams {
    /// Points sampled on each side (AirPlanes: 200k).
    pub samples: usize,
    /// Seed of the sampler, the same for both sides, so a prediction identical to the ground
    /// truth samples the same points and scores exactly 0 distance.
    pub seed: u64,
    /// Nearest distances are clipped here, in metres (AirPlanes: 1 m).
    pub max_dist: f64,
    /// Precision / recall threshold, in metres (AirPlanes: 5 cm).
    pub fscore_threshold: f64,
    /// GT planes scored by the planar metrics (AirPlanes: the top 20).
    pub top_planes: usize,
    /// Predicted planes with fewer samples are left out of the planar metrics (AirPlanes: 21).
    pub planar_min_points: usize,
    /// Topology thresholds in metres (the paper: 0.05, 0.1, 0.2, 0.5).
    pub topology_thresholds: Vec<f64>,
    /// Largest angle between paired plane normals, in degrees.
    pub plane_angle_deg: f64,
    /// Points sampled per plane for the topology plane distance.
    pub plane_samples: usize,
}

impl Default for EvalParams {
    fn default() -> Self {
        EvalParams {
            samples: 200_000,
            seed: 0,
            max_dist: 1.0,
            fscore_threshold: 0.05,
            top_planes: 20,
            planar_min_points: 21,
            topology_thresholds: vec![0.05, 0.1, 0.2, 0.5],
            plane_angle_deg: 10.0,
            plane_samples: 500,
        }
    }
}

/// Everything `metrics.json` holds. Distances in centimetres, geometry ratios in percent,
/// segmentation and topology scores as fractions, as the paper's tables print them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Which ground truth these scores are against: "observed" (what the views see) or "all".
    /// Files written before the field existed were scored against all of it.
    #[serde(default = "truth_all")]
    pub truth: Truth,
    /// How many GT elements the views observe, where the ground truth says.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observed: Option<crate::scene::observed::ObservedCounts>,
    pub chamfer_cm: f64,
    pub fscore_pct: f64,
    pub accuracy_cm: f64,
    pub completeness_cm: f64,
    pub precision_pct: f64,
    pub recall_pct: f64,
    pub planar_fidelity_cm: f64,
    pub planar_accuracy_cm: f64,
    pub planar_chamfer_cm: f64,
    pub voi: f64,
    pub ri: f64,
    pub sc: f64,
    /// Keyed by threshold in metres as written in the paper ("0.05", "0.1", "0.2", "0.5").
    pub topology: BTreeMap<String, TopologyScores>,
    pub planar_matches: Vec<PlanarMatch>,
    /// The matched planes' angle and offset errors and the plane counts (Table 3).
    #[serde(default)]
    pub plane_errors: plane_errors::PlaneErrors,
    pub pred_points: usize,
    pub gt_points: usize,
    pub params: EvalParams,
}

fn truth_all() -> Truth {
    Truth::All
}

/// One scored GT plane of the planar metrics and the predicted plane it was matched to.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlanarMatch {
    pub gt_plane: u32,
    pub pred_plane: Option<u32>,
    pub gt_points: usize,
    pub fidelity_cm: f64,
    pub accuracy_cm: f64,
}

/// Wall-clock seconds per part of one evaluation (printed by the command and by bench).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EvalTimings {
    pub sampling: f64,
    pub geometry: f64,
    pub planar: f64,
    pub segmentation: f64,
    pub topology: f64,
    pub total: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("predicted model: {0}")]
    InvalidPrediction(String),
    #[error("ground-truth model: {0}")]
    InvalidGroundTruth(String),
    #[error("the ground-truth mesh has no area to sample points on")]
    EmptyGroundTruth,
    #[error("{path}: {problem}")]
    MissingGroundTruth { path: String, problem: String },
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Io(#[from] IoError),
}

/// Scores `pred` against the GT model (for topology) and the GT mesh (for everything sampled).
pub fn evaluate(
    pred: &StructuredModel,
    gt_model: &StructuredModel,
    gt_mesh: &PlaneMesh,
    params: &EvalParams,
) -> Result<Metrics, EvalError> {
    evaluate_timed(pred, gt_model, gt_mesh, params).map(|(m, _)| m)
}

/// The entry point for `bench` and the pipeline's report: scores against a dataset's ground
/// truth, the observed part or all of it (`truth`; observed falls back to all where the dataset
/// does not say what was observed, and `Metrics::truth` says which was used), tessellating the
/// GT model when the dataset carries no mesh.
pub fn evaluate_ground_truth(
    pred: &StructuredModel,
    gt: &GroundTruth,
    truth: Truth,
    params: &EvalParams,
) -> Result<(Metrics, EvalTimings), EvalError> {
    let built;
    let mesh = match &gt.mesh {
        Some(mesh) => mesh,
        None => {
            built = PlaneMesh::from_model(&gt.model);
            &built
        }
    };
    let chosen = truth::choose(&gt.model, mesh, gt.observed.as_ref(), truth);
    evaluate_chosen(pred, &chosen, params)
}

/// Scores against a chosen truth and records which it was in the metrics.
pub fn evaluate_chosen(
    pred: &StructuredModel,
    chosen: &truth::ChosenTruth,
    params: &EvalParams,
) -> Result<(Metrics, EvalTimings), EvalError> {
    let (mut m, t) = evaluate_timed(pred, &chosen.model, &chosen.mesh, params)?;
    m.truth = chosen.truth;
    m.observed = chosen.counts;
    Ok((m, t))
}

/// `evaluate` with the seconds each part took.
pub fn evaluate_timed(
    pred: &StructuredModel,
    gt_model: &StructuredModel,
    gt_mesh: &PlaneMesh,
    params: &EvalParams,
) -> Result<(Metrics, EvalTimings), EvalError> {
    pred.validate().map_err(EvalError::InvalidPrediction)?;
    gt_model.validate().map_err(EvalError::InvalidGroundTruth)?;
    let start = Instant::now();
    let mut clock = Lap(Instant::now());
    let mut t = EvalTimings::default();

    let pred_cloud =
        sampling::sample_mesh(&PlaneMesh::from_model(pred), params.samples, params.seed);
    let gt_cloud = sampling::sample_mesh(gt_mesh, params.samples, params.seed);
    if gt_cloud.is_empty() {
        return Err(EvalError::EmptyGroundTruth);
    }
    t.sampling = clock.lap();

    let table = |m: &StructuredModel| -> nearest::PlaneTable {
        m.planes
            .iter()
            .map(|p| (p.id as u32, (p.plane.normal, p.plane.d)))
            .collect()
    };
    let (pred_planes, gt_planes) = (table(pred), table(gt_model));
    let pred_index = nearest::SurfaceIndex::new(&pred_cloud, &pred_planes);
    let gt_index = nearest::SurfaceIndex::new(&gt_cloud, &gt_planes);
    let pred_to_gt = nearest::nearest_all(gt_index.as_ref(), &pred_cloud.points, params.max_dist);
    let gt_to_pred = nearest::nearest_all(pred_index.as_ref(), &gt_cloud.points, params.max_dist);
    let geo = geometry::scores(
        &pred_to_gt.distances,
        &gt_to_pred.distances,
        params.fscore_threshold,
        params.max_dist,
    );
    t.geometry = clock.lap();

    let planar_params = planar::PlanarParams {
        top_planes: params.top_planes,
        min_pred_points: params.planar_min_points,
        max_dist: params.max_dist,
    };
    let planar = planar::planar_scores(
        &pred_cloud,
        &gt_cloud,
        &pred_planes,
        &gt_planes,
        &planar_params,
    );
    let bounded = |m: &StructuredModel| m.planes.iter().filter(|p| !p.polygons.is_empty()).count();
    let plane_errors = plane_errors::plane_errors(
        &planar.matches,
        &gt_cloud,
        &pred_planes,
        &gt_planes,
        (bounded(pred), bounded(gt_model)),
    );
    t.planar = clock.lap();

    // Each GT point takes the plane id of its nearest predicted point (None: no prediction).
    let transferred: Vec<Option<u32>> = gt_to_pred
        .indices
        .iter()
        .map(|i| i.map(|i| pred_cloud.plane_ids[i]))
        .collect();
    let seg = segmentation::segmentation_scores(&gt_cloud.plane_ids, &transferred);
    t.segmentation = clock.lap();

    let topo_params = topology::TopologyParams {
        thresholds: &params.topology_thresholds,
        plane_angle_deg: params.plane_angle_deg,
        plane_samples: params.plane_samples,
        seed: params.seed,
    };
    let topo = topology::topology_scores(pred, gt_model, &topo_params);
    t.topology = clock.lap();
    t.total = start.elapsed().as_secs_f64();

    let cm = |m: f64| m * 100.0;
    let metrics = Metrics {
        truth: Truth::All,
        observed: None,
        chamfer_cm: cm(geo.chamfer),
        fscore_pct: 100.0 * geo.fscore,
        accuracy_cm: cm(geo.accuracy),
        completeness_cm: cm(geo.completeness),
        precision_pct: 100.0 * geo.precision,
        recall_pct: 100.0 * geo.recall,
        planar_fidelity_cm: cm(planar.fidelity),
        planar_accuracy_cm: cm(planar.accuracy),
        planar_chamfer_cm: cm(planar.chamfer),
        voi: seg.voi,
        ri: seg.ri,
        sc: seg.sc,
        topology: params
            .topology_thresholds
            .iter()
            .map(|t| format!("{t}"))
            .zip(topo)
            .collect(),
        planar_matches: planar
            .matches
            .iter()
            .map(|m| PlanarMatch {
                gt_plane: m.gt_plane,
                pred_plane: m.pred_plane,
                gt_points: m.gt_points,
                fidelity_cm: cm(m.fidelity),
                accuracy_cm: cm(m.accuracy),
            })
            .collect(),
        plane_errors,
        pred_points: pred_cloud.len(),
        gt_points: gt_cloud.len(),
        params: params.clone(),
    };
    Ok((metrics, t))
}

struct Lap(Instant);

impl Lap {
    fn lap(&mut self) -> f64 {
        let now = Instant::now();
        let s = (now - self.0).as_secs_f64();
        self.0 = now;
        s
    }
}

/// Where a ground truth was read from, and what it holds.
pub struct GroundTruthFiles {
    pub dir: PathBuf,
    pub model: StructuredModel,
    pub mesh: PlaneMesh,
    /// `observed.json`, when the ground truth says what the views observe.
    pub observed: Option<crate::scene::Observed>,
}

/// Reads `model.json` and `mesh.ply` from a dataset folder's `gt/`, or from `dir` itself when
/// it is the `gt/` folder.
pub fn load_ground_truth(dir: &Path) -> Result<GroundTruthFiles, EvalError> {
    if !dir.is_dir() {
        return Err(EvalError::MissingGroundTruth {
            path: io::show(dir),
            problem: "not a folder (expected a dataset folder with gt/, or the gt/ folder)".into(),
        });
    }
    let gt_dir = if dir.join("gt").join("model.json").is_file() {
        dir.join("gt")
    } else {
        dir.to_path_buf()
    };
    for name in ["model.json", "mesh.ply"] {
        if !gt_dir.join(name).is_file() {
            return Err(EvalError::MissingGroundTruth {
                path: io::show(dir),
                problem: format!(
                    "no {name} here or in gt/ (expected gt/model.json and gt/mesh.ply)"
                ),
            });
        }
    }
    let model = StructuredModel::load(&gt_dir.join("model.json"))?;
    let mesh = PlaneMesh::load_ply(&gt_dir.join("mesh.ply"))?;
    let observed_path = gt_dir.join(crate::scene::dataset::OBSERVED_FILE);
    let observed = if observed_path.is_file() {
        Some(
            crate::scene::Observed::load(&observed_path)
                .map_err(|e| EvalError::InvalidGroundTruth(e.to_string()))?,
        )
    } else {
        None
    };
    Ok(GroundTruthFiles {
        dir: gt_dir,
        model,
        mesh,
        observed,
    })
}
