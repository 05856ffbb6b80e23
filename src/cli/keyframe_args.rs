//! `--keyframes N` / `--keyframe-overlap SHARE`: the keyframe flags `reconstruct`, `init` and
//! `import` share (`scene::keyframes` does the choosing).

use crate::scene::keyframes::{KeyframeRule, KeyframeSelection, KeyframeView};
use crate::scene::Dataset;

#[derive(clap::Args, Debug, Clone, Default)]
pub struct KeyframeArgs {
    /// Keep at most N views of a long sequence, chosen by camera motion and view overlap
    /// (the overlap share under which a view is kept is searched for; the choice is
    /// printed). Without it or --keyframe-overlap every view is used.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(2..))]
    pub keyframes: Option<u64>,
    /// Keep a view when what it sees overlaps the last kept view by less than this share
    /// (0.7: a new keyframe every 30% of new view), measured with the views' depth where
    /// they have it.
    #[arg(long, value_name = "SHARE", conflicts_with = "keyframes")]
    pub keyframe_overlap: Option<f64>,
}

impl KeyframeArgs {
    /// The rule the flags give, or None for every view.
    pub fn rule(&self) -> anyhow::Result<Option<KeyframeRule>> {
        if let Some(s) = self.keyframe_overlap {
            anyhow::ensure!(
                s.is_finite() && s > 0.0 && s < 1.0,
                "--keyframe-overlap {s} is not a share between 0 and 1 (0.7 is 70%)"
            );
            return Ok(Some(KeyframeRule::MinOverlap(s)));
        }
        Ok(self.keyframes.map(|n| KeyframeRule::Count(n as usize)))
    }

    /// Reduces `ds` to its keyframes where the flags ask for it, and prints the choice.
    pub fn apply(&self, ds: &mut Dataset) -> anyhow::Result<Option<KeyframeSelection>> {
        let Some(rule) = self.rule()? else {
            return Ok(None);
        };
        let sel = ds.select_keyframes(rule);
        println!("{}", sel.describe());
        Ok(Some(sel))
    }

    /// The keyframes of an import's frames, from their poses alone (depth is read later).
    pub fn select_cameras(
        &self,
        cameras: &[crate::scene::Camera],
    ) -> anyhow::Result<Option<KeyframeSelection>> {
        let Some(rule) = self.rule()? else {
            return Ok(None);
        };
        let views: Vec<KeyframeView> = cameras
            .iter()
            .map(|c| KeyframeView {
                camera: *c,
                depth: None,
            })
            .collect();
        Ok(Some(crate::scene::keyframes::select(&views, rule)))
    }
}
