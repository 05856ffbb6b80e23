//! Adjacency verification (paper 3.3, "Adjacency Verification"): for each global adjacency,
//! mu_ij per view = the mean pixel distance of its boundary pixels B_ij to the projection of
//! the 3D intersection line of the *current* planes, the median over views, and the keep
//! decision (the median of mu_ij over its limit under 1, planes not near-parallel), overridden
//! by the user's decision. The limit scales with the view (`AssembleParams::max_mu_frac` of
//! its diagonal) and the noise of the observation's own boundary (`max_mu_rms`), so that one
//! setting holds from 320x240 synthetic rooms to 640x480 sensor captures.

use serde::{Deserialize, Serialize};

use super::decisions::{plane_angle_deg, Decision, Decisions};
use super::AssembleParams;
use crate::init::{AdjacencyObservation, InitResult};
use crate::model::geometry::Plane;
use crate::model::residual::residual;
use crate::scene::Camera;

/// mu of one observation: the mean distance (px) of its B_ij pixel centres to the image of
/// the planes' intersection line (`model::residual`, the same number L_topo and the app use).
pub fn observation_mu(
    camera: &Camera,
    a: &Plane,
    b: &Plane,
    obs: &AdjacencyObservation,
) -> Option<f64> {
    residual(camera, a, b, &obs.boundary).map(|r| r.mu)
}

/// Why an adjacency was kept or dropped.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Verified,
    Accepted,
    Rejected,
    /// Median mu at or over its limit.
    HighResidual,
    /// The planes are closer to parallel than the minimum angle.
    NearParallel,
    /// No view could measure mu (line through the camera centre, empty B_ij).
    Unmeasured,
}

impl Verdict {
    pub fn kept(&self) -> bool {
        matches!(self, Verdict::Verified | Verdict::Accepted)
    }
}

/// Verification of one global adjacency.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdjacencyReport {
    /// Id of the `Adjacency` in the `InitResult`.
    pub adjacency: usize,
    pub planes: [usize; 2],
    /// Median over its observations of mu_ij (px); None if none could be measured.
    pub median_mu_px: Option<f64>,
    /// Median over the same observations of their limits (px).
    #[serde(default)]
    pub limit_px: Option<f64>,
    /// Views it was observed in, ascending.
    pub views: Vec<usize>,
    pub angle_deg: f64,
    pub decision: Decision,
    pub kept: bool,
    pub verdict: Verdict,
}

pub fn verify(
    planes: &[Plane],
    init: &InitResult,
    cameras: &[Camera],
    decisions: &Decisions,
    params: &AssembleParams,
) -> Vec<AdjacencyReport> {
    init.adjacencies
        .iter()
        .map(|adj| {
            let [a, b] = adj.planes;
            let angle = plane_angle_deg(&planes[a], &planes[b]);
            let line = planes[a].meet(&planes[b]);
            let measured: Vec<(f64, f64)> = adj
                .observations
                .iter()
                .filter_map(|&r| {
                    let obs = init.observation(r);
                    let mu = observation_mu(&cameras[r.view], &planes[a], &planes[b], obs)?;
                    Some((mu, observation_limit(&cameras[r.view], obs, params)))
                })
                .collect();
            let sorted = |f: fn(&(f64, f64)) -> f64| {
                let mut v: Vec<f64> = measured.iter().map(f).collect();
                v.sort_by(f64::total_cmp);
                median_sorted(&v)
            };
            let median = sorted(|m| m.0);
            let limit = sorted(|m| m.1);
            // Beyond its limit in more than half of its views (a limit of zero rejects all).
            let ratio = sorted(|m| if m.1 > 0.0 { m.0 / m.1 } else { f64::INFINITY });
            let mut views: Vec<usize> = adj.observations.iter().map(|r| r.view).collect();
            views.dedup();
            let decision = decisions.get(a, b);
            let near_parallel = angle < params.min_angle_deg || line.is_none();
            let verdict = match (decision, median) {
                _ if near_parallel => Verdict::NearParallel,
                (Decision::Reject, _) => Verdict::Rejected,
                (Decision::Accept, _) => Verdict::Accepted,
                (Decision::Auto, None) => Verdict::Unmeasured,
                (Decision::Auto, Some(_)) if ratio.is_some_and(|r| r < 1.0) => Verdict::Verified,
                (Decision::Auto, Some(_)) => Verdict::HighResidual,
            };
            AdjacencyReport {
                adjacency: adj.id,
                planes: adj.planes,
                median_mu_px: median,
                limit_px: limit,
                views,
                angle_deg: angle,
                decision,
                kept: verdict.kept(),
                verdict,
            }
        })
        .collect()
}

/// The largest mu (px) at which one observation verifies its pair.
pub fn observation_limit(
    camera: &Camera,
    obs: &AdjacencyObservation,
    params: &AssembleParams,
) -> f64 {
    let (w, h) = (
        camera.intrinsics.width as f64,
        camera.intrinsics.height as f64,
    );
    params.max_mu_frac * w.hypot(h) + params.max_mu_rms * obs.rms_px
}

fn median_sorted(v: &[f64]) -> Option<f64> {
    match v.len() {
        0 => None,
        n if n % 2 == 1 => Some(v[n / 2]),
        n => Some(0.5 * (v[n / 2 - 1] + v[n / 2])),
    }
}
