//! `topogs import tum|scannet SRC --out DIR`: convert an RGB-D layout that the loaders do not read
//! in place into a transforms.json dataset. Parsing and writing live in `scene::tum`,
//! `scene::scannet` and `scene::import`; this file holds the arguments and the progress bar.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;

use crate::scene::import::{self, Selection, Source};
use crate::scene::{scannet, tum};

/// Convert a TUM RGB-D sequence or a ScanNet scene export into a dataset folder that every
/// other command reads.
///
/// Writes DIR/images/*.png, DIR/depth/*.png (16-bit millimetres, 0 = no depth) and
/// DIR/transforms.json (poses as nerfstudio's OpenGL camera-to-world); transforms.json comes
/// last, so an interrupted import leaves no half dataset. `topogs import tum --help` and
/// `topogs import scannet --help` say how each layout is read.
///
/// Examples:
///   topogs import tum rgbd_dataset_freiburg1_desk --out data/fr1_desk --stride 10
///   topogs import tum fr3_office --out data/fr3 --intrinsics 535.4,539.2,320.1,247.6
///   topogs import scannet scene0000_00 --out data/scene0000 --stride 20 --max-frames 100
///   topogs info data/fr1_desk
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct ImportArgs {
    #[command(subcommand)]
    pub source: ImportSource,
}

#[derive(clap::Subcommand, Debug)]
pub enum ImportSource {
    Tum(TumArgs),
    Scannet(ScannetArgs),
}

/// Where the output goes and which frames are taken; shared by every source.
#[derive(clap::Args, Debug)]
pub struct OutArgs {
    /// Output dataset folder (created; files of the same name are replaced).
    #[arg(long)]
    pub out: PathBuf,
    /// Take every K-th frame (consecutive RGB-D frames at 30 Hz are nearly the same view).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub stride: u64,
    /// At most N frames (after --stride).
    #[arg(long)]
    pub max_frames: Option<usize>,
    /// Keyframes of what --stride and --max-frames leave, by camera motion and view overlap
    /// (from the poses alone, the views' depth taken as 2.5 m).
    #[command(flatten)]
    pub keyframes: super::keyframe_args::KeyframeArgs,
}

impl OutArgs {
    fn selection(&self) -> Selection {
        Selection {
            stride: self.stride as usize,
            max_frames: self.max_frames,
        }
    }
}

/// A TUM RGB-D sequence folder: rgb.txt, depth.txt, groundtruth.txt and the rgb/, depth/ PNGs.
///
/// Each colour frame is matched to the nearest depth frame and the ground-truth pose
/// (interpolated) within 0.02 s, as TUM's associate.py does; frames missing either are skipped
/// and counted. Depth is read at 5000 units per metre and written in millimetres. The
/// sequence's intrinsics are not in the data: pass --intrinsics, else the ROS default
/// 525,525,319.5,239.5 is used (and said).
///
/// Example:
///   topogs import tum rgbd_dataset_freiburg1_desk --out data/fr1_desk --stride 10
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct TumArgs {
    /// The sequence folder (the one holding rgb.txt).
    pub src: PathBuf,
    #[command(flatten)]
    pub out: OutArgs,
    /// fx,fy,cx,cy in pixels, e.g. TUM's fr1: 517.3,516.5,318.6,255.3.
    #[arg(long, value_parser = parse_intrinsics)]
    pub intrinsics: Option<Intrinsics4>,
}

/// A ScanNet scene export (SensReader output): color/N.jpg, depth/N.png (mm), pose/N.txt,
/// intrinsic/intrinsic_depth.txt and intrinsic_color.txt.
///
/// Colour and depth are assumed registered, as the export treats them: the output camera is
/// the depth camera, and the 1296x968 colour is resized to the 640x480 depth. Frames whose pose
/// is -inf (lost tracking) are skipped and named.
///
/// Example:
///   topogs import scannet scans/scene0000_00/export --out data/scene0000 --stride 20
#[derive(clap::Args, Debug)]
#[command(verbatim_doc_comment)]
pub struct ScannetArgs {
    /// The export folder (the one holding color/, depth/, pose/, intrinsic/).
    pub src: PathBuf,
    #[command(flatten)]
    pub out: OutArgs,
}

/// fx, fy, cx, cy as given on the command line.
#[derive(Clone, Copy, Debug)]
pub struct Intrinsics4(pub [f64; 4]);

fn parse_intrinsics(s: &str) -> Result<Intrinsics4, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("'{s}' is not four numbers fx,fy,cx,cy"))?;
    match v[..] {
        [fx, fy, cx, cy] if v.iter().all(|x| x.is_finite()) && fx > 0.0 && fy > 0.0 => {
            Ok(Intrinsics4([fx, fy, cx, cy]))
        }
        _ => Err(format!(
            "'{s}' must be four finite numbers fx,fy,cx,cy with positive focal lengths"
        )),
    }
}

pub fn run(args: ImportArgs) -> anyhow::Result<()> {
    let (what, src, out, source) = match &args.source {
        ImportSource::Tum(a) => {
            let opts = tum::TumOptions {
                intrinsics: a.intrinsics.map(|k| k.0),
                selection: a.out.selection(),
            };
            ("TUM", &a.src, &a.out, tum::read(&a.src, &opts)?)
        }
        ImportSource::Scannet(a) => (
            "ScanNet",
            &a.src,
            &a.out,
            scannet::read(&a.src, &a.out.selection())?,
        ),
    };
    let mut source = source;
    let cameras: Vec<_> = source.frames.iter().map(|f| f.camera).collect();
    if let Some(sel) = out.keyframes.select_cameras(&cameras)? {
        println!("{}", sel.describe());
        sel.retain(&mut source.frames);
    }
    write(what, src, &out.out, &source)
}

fn write(
    what: &str,
    src: &std::path::Path,
    out: &std::path::Path,
    source: &Source,
) -> anyhow::Result<()> {
    for n in &source.notes {
        println!("note: {n}");
    }
    let start = Instant::now();
    let bar = crate::progress::bar(source.frames.len() as u64, "import");
    import::write(source, out, &|| bar.inc(1))
        .with_context(|| format!("writing {}", out.display()))?;
    bar.finish_and_clear();
    let k = source.frames[0].camera.intrinsics;
    println!(
        "imported {} {what} frames ({}x{}) from {} to {} in {:.1} s",
        source.frames.len(),
        k.width,
        k.height,
        src.display(),
        out.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}
