//! Geometry metrics (AirPlanes' `compute_point_cloud_metrics`): accuracy, completeness,
//! Chamfer distance, precision, recall and F-score from the clipped nearest-neighbour distances
//! between the predicted and ground-truth samples. The distances come from `nearest`, the
//! samples from `sampling`.

/// The whole-scene geometry scores, in metres and fractions (the report converts units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GeometryScores {
    pub accuracy: f64,
    pub completeness: f64,
    pub chamfer: f64,
    pub precision: f64,
    pub recall: f64,
    pub fscore: f64,
}

/// Scores from the two directions of clipped nearest distances: `pred_to_gt` for each
/// predicted point, `gt_to_pred` for each ground-truth point. An empty prediction scores
/// max_dist and zero, as in AirPlanes.
pub fn scores(
    pred_to_gt: &[f64],
    gt_to_pred: &[f64],
    threshold: f64,
    max_dist: f64,
) -> GeometryScores {
    if pred_to_gt.is_empty() {
        return GeometryScores {
            accuracy: max_dist,
            completeness: max_dist,
            chamfer: max_dist,
            precision: 0.0,
            recall: 0.0,
            fscore: 0.0,
        };
    }
    let accuracy = mean(pred_to_gt);
    let completeness = mean(gt_to_pred);
    let within =
        |d: &[f64]| d.iter().filter(|&&x| x <= threshold).count() as f64 / d.len().max(1) as f64;
    let (precision, recall) = (within(pred_to_gt), within(gt_to_pred));
    let fscore = if precision + recall > 0.0 {
        2.0 * precision * recall / (precision + recall)
    } else {
        0.0
    };
    GeometryScores {
        accuracy,
        completeness,
        chamfer: 0.5 * (accuracy + completeness),
        precision,
        recall,
        fscore,
    }
}

pub fn mean(values: &[f64]) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.iter().sum::<f64>() / values.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fscore_is_the_harmonic_mean_of_precision_and_recall() {
        // Precision 1/2 (one of two predicted points within 5 cm), recall 1 (the one GT point).
        let s = scores(&[0.01, 0.2], &[0.01], 0.05, 1.0);
        assert!((s.precision - 0.5).abs() < 1e-12 && (s.recall - 1.0).abs() < 1e-12);
        assert!((s.fscore - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.chamfer - 0.5 * (0.105 + 0.01)).abs() < 1e-12);
    }

    #[test]
    fn an_empty_prediction_scores_the_worst_values() {
        let s = scores(&[], &[1.0, 1.0], 0.05, 1.0);
        assert_eq!((s.chamfer, s.fscore), (1.0, 0.0));
    }
}
