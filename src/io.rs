//! File plumbing shared by every stage: JSON read with errors that name the file and the
//! problem, atomic writes (temp file, fsync, rename) so a crash never leaves a half-written
//! output or loses a previous save, PNG read/write at 8 and 16 bits (and JPEG read, for the
//! RGB-D layouts that store colour so), and float32 `.npy`.
//! Nothing here knows about scenes or models.

#![cfg_attr(not(test), warn(clippy::unwrap_used, clippy::indexing_slicing))]

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::Serialize;

#[derive(Debug, thiserror::Error)]
pub enum IoError {
    #[error("{path}: {source}")]
    Os {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: malformed JSON: {message}")]
    Json { path: String, message: String },
    #[error("{path}: {problem}")]
    Format { path: String, problem: String },
}

pub fn show(path: &Path) -> String {
    path.display().to_string()
}

fn os(path: &Path) -> impl FnOnce(std::io::Error) -> IoError + '_ {
    move |source| IoError::Os {
        path: show(path),
        source,
    }
}

pub fn format_err(path: &Path, problem: impl Into<String>) -> IoError {
    IoError::Format {
        path: show(path),
        problem: problem.into(),
    }
}

pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<T, IoError> {
    let bytes = fs::read(path).map_err(os(path))?;
    parse_json(path, &bytes)
}

/// A text file's contents; a file that is not UTF-8 is named as such.
pub fn read_string(path: &Path) -> Result<String, IoError> {
    let bytes = fs::read(path).map_err(os(path))?;
    String::from_utf8(bytes).map_err(|e| format_err(path, format!("not UTF-8 text: {e}")))
}

/// Parses JSON already read from `path` (which names it in errors).
pub fn parse_json<T: DeserializeOwned>(path: &Path, bytes: &[u8]) -> Result<T, IoError> {
    let text = std::str::from_utf8(bytes).map_err(|e| IoError::Json {
        path: show(path),
        message: format!("not UTF-8 text: {e}"),
    })?;
    serde_json::from_str(text).map_err(|e| {
        // Python's json module writes NaN and Infinity, which JSON does not have: say so.
        let hint = ["NaN", "Infinity"]
            .iter()
            .find(|w| text.contains(*w))
            .map(|w| format!(" ({w} is not a number in JSON)"));
        IoError::Json {
            path: show(path),
            message: format!("{e}{}", hint.unwrap_or_default()),
        }
    })
}

/// FNV-1a, 64 bits: a project manifest's check that a file is the one it wrote (against
/// torn or flipped bytes, not against an adversary).
pub fn checksum(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Writes bytes so that `path` holds either its old content or all of the new, never a part.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp: PathBuf = dir.join(format!(".{name}.{}.tmp", std::process::id()));
    let result = (|| {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        fs::rename(&tmp, path)?;
        // The rename is durable only once the directory entry is.
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result.map_err(os(path))
}

pub fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> Result<(), IoError> {
    let text = serde_json::to_vec_pretty(value).expect("serializing plain data cannot fail");
    write_atomic(path, &text)
}

pub fn create_dir_all(path: &Path) -> Result<(), IoError> {
    fs::create_dir_all(path).map_err(os(path))
}

fn encode_png(
    path: &Path,
    width: u32,
    height: u32,
    color: image::ExtendedColorType,
    bytes: &[u8],
) -> Result<(), IoError> {
    use image::ImageEncoder;
    let mut buf = Vec::new();
    image::codecs::png::PngEncoder::new(&mut buf)
        .write_image(bytes, width, height, color)
        .map_err(|e| format_err(path, format!("cannot encode PNG: {e}")))?;
    write_atomic(path, &buf)
}

pub fn write_rgb8_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), IoError> {
    encode_png(path, width, height, image::ExtendedColorType::Rgb8, rgb)
}

pub fn write_rgba8_png(path: &Path, width: u32, height: u32, rgba: &[u8]) -> Result<(), IoError> {
    encode_png(path, width, height, image::ExtendedColorType::Rgba8, rgba)
}

pub fn write_gray16_png(path: &Path, width: u32, height: u32, v: &[u16]) -> Result<(), IoError> {
    // The encoder takes native-endian samples and writes PNG's big-endian itself.
    let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_ne_bytes()).collect();
    encode_png(path, width, height, image::ExtendedColorType::L16, &bytes)
}

/// Largest image side and decoded size we accept: a header claiming more is refused before
/// the pixels are allocated (a 16384 x 16384 16-bit image is 512 MiB).
pub const MAX_IMAGE_SIDE: u32 = 16384;
const MAX_IMAGE_ALLOC: u64 = 1 << 30;

fn image_limits() -> image::Limits {
    let mut l = image::Limits::default();
    l.max_image_width = Some(MAX_IMAGE_SIDE);
    l.max_image_height = Some(MAX_IMAGE_SIDE);
    l.max_alloc = Some(MAX_IMAGE_ALLOC);
    l
}

fn open_image(path: &Path) -> Result<image::DynamicImage, IoError> {
    // The header first, so that a refused size is named rather than "exceeds limit".
    let (w, h) = image_size(path)?;
    if w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE {
        return Err(format_err(
            path,
            format!("the header claims {w}x{h} pixels, more than {MAX_IMAGE_SIDE} on a side"),
        ));
    }
    let reader = image::ImageReader::open(path).map_err(os(path))?;
    let mut reader = reader
        .with_guessed_format()
        .map_err(|e| format_err(path, format!("cannot read image: {e}")))?;
    reader.limits(image_limits());
    reader
        .decode()
        .map_err(|e| format_err(path, format!("corrupt or unsupported image: {e}")))
}

/// Reads any 8- or 16-bit colour or grey PNG, or a JPEG, as 8-bit RGB.
pub fn read_rgb8(path: &Path) -> Result<image::RgbImage, IoError> {
    Ok(open_image(path)?.to_rgb8())
}

/// A single-channel PNG with the bit depth it was stored at, so that a caller for whom 8 bits
/// cannot be right (depth) can refuse it instead of reading 256 levels as millimetres.
pub struct GrayImage {
    pub width: u32,
    pub height: u32,
    pub bits: u8,
    pub samples: Vec<u16>,
}

/// Reads a single-channel 8- or 16-bit PNG; refuses colour images so that a mislabelled file
/// is not silently reinterpreted.
pub fn read_gray(path: &Path) -> Result<GrayImage, IoError> {
    match open_image(path)? {
        image::DynamicImage::ImageLuma16(g) => Ok(GrayImage {
            width: g.width(),
            height: g.height(),
            bits: 16,
            samples: g.into_raw(),
        }),
        image::DynamicImage::ImageLuma8(g) => Ok(GrayImage {
            width: g.width(),
            height: g.height(),
            bits: 8,
            samples: g.into_raw().into_iter().map(u16::from).collect(),
        }),
        other => Err(format_err(
            path,
            format!(
                "expected a single-channel 16-bit PNG, found {:?}",
                other.color()
            ),
        )),
    }
}

/// Reads a single-channel PNG of labels (masks, plane ids); 8-bit labels are widened, as a
/// label's value does not depend on the bit depth it was stored at.
pub fn read_gray16(path: &Path) -> Result<(u32, u32, Vec<u16>), IoError> {
    let g = read_gray(path)?;
    Ok((g.width, g.height, g.samples))
}

/// Width and height from an image's header, without decoding its pixels.
pub fn image_size(path: &Path) -> Result<(u32, u32), IoError> {
    image::ImageReader::open(path)
        .map_err(os(path))?
        .with_guessed_format()
        .map_err(|e| format_err(path, format!("cannot read image: {e}")))?
        .into_dimensions()
        .map_err(|e| format_err(path, format!("corrupt or unsupported image: {e}")))
}

/// A float32 array read from or written to `.npy` (little-endian, C order).
#[derive(Clone, Debug, PartialEq)]
pub struct NpyF32 {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

pub fn write_npy_f32(path: &Path, shape: &[usize], data: &[f32]) -> Result<(), IoError> {
    assert_eq!(
        shape.iter().product::<usize>(),
        data.len(),
        "npy shape does not match data"
    );
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_txt = match dims.as_slice() {
        [one] => format!("({one},)"),
        _ => format!("({})", dims.join(", ")),
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_txt}, }}");
    // The header is padded so that the data starts on a 64-byte boundary (npy format 1.0).
    let unpadded = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + 4 * data.len());
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    write_atomic(path, &out)
}

pub fn read_npy_f32(path: &Path) -> Result<NpyF32, IoError> {
    let bytes = fs::read(path).map_err(os(path))?;
    parse_npy_f32(&bytes).map_err(|p| format_err(path, p))
}

fn parse_npy_f32(bytes: &[u8]) -> Result<NpyF32, String> {
    let [b'\x93', b'N', b'U', b'M', b'P', b'Y', version, _, rest @ ..] = bytes else {
        return Err("not a .npy file".into());
    };
    let (hlen, start) = match (version, rest) {
        (1, [a, b, ..]) => (u16::from_le_bytes([*a, *b]) as usize, 10),
        (2 | 3, [a, b, c, d, ..]) => (u32::from_le_bytes([*a, *b, *c, *d]) as usize, 12),
        (1..=3, _) => return Err("truncated .npy header".into()),
        (v, _) => return Err(format!("unsupported .npy version {v}")),
    };
    let header = bytes
        .get(start..start + hlen)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or("truncated .npy header")?;
    if !header.contains("'<f4'") {
        return Err(format!(
            "expected float32 little-endian ('<f4'), header is {}",
            header.trim()
        ));
    }
    if header.contains("'fortran_order': True") {
        return Err("Fortran-ordered arrays are not supported".into());
    }
    let open = header.find("'shape':").ok_or("no shape in .npy header")?;
    let rest = header.get(open..).unwrap_or_default();
    let (l, r) = (
        rest.find('(').ok_or("bad shape")?,
        rest.find(')').ok_or("bad shape")?,
    );
    let shape: Vec<usize> = rest
        .get(l + 1..r)
        .ok_or("bad shape")?
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| format!("bad shape entry '{s}'"))
        })
        .collect::<Result<_, _>>()?;
    let count = shape
        .iter()
        .try_fold(1usize, |a, &b| a.checked_mul(b))
        .ok_or("shape overflows")?;
    let body = bytes.get(start + hlen..).unwrap_or_default();
    if body.len() != count.checked_mul(4).ok_or("shape overflows")? {
        return Err(format!(
            "shape {shape:?} needs {} bytes of data, file has {}",
            count * 4,
            body.len()
        ));
    }
    let data = body
        .chunks_exact(4)
        .filter_map(|c| c.try_into().ok().map(f32::from_le_bytes))
        .collect();
    Ok(NpyF32 { shape, data })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npy");
        let data: Vec<f32> = (0..24).map(|i| i as f32 * 0.5).collect();
        write_npy_f32(&p, &[2, 4, 3], &data).unwrap();
        let back = read_npy_f32(&p).unwrap();
        assert_eq!(back.shape, vec![2, 4, 3]);
        assert_eq!(back.data, data);
        let raw = fs::read(&p).unwrap();
        assert_eq!(
            (raw.len() - 24 * 4) % 64,
            0,
            "data must start 64-byte aligned"
        );
    }

    #[test]
    fn truncated_npy_is_an_error_not_a_panic() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.npy");
        write_npy_f32(&p, &[10], &[1.0; 10]).unwrap();
        let raw = fs::read(&p).unwrap();
        fs::write(&p, &raw[..raw.len() - 3]).unwrap();
        let err = read_npy_f32(&p).unwrap_err().to_string();
        assert!(err.contains("a.npy") && err.contains("bytes"), "{err}");
    }

    #[test]
    fn atomic_write_to_a_missing_folder_fails_and_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("nope").join("x.json");
        assert!(write_atomic(&p, b"{}").is_err());
        assert!(!dir.path().join("nope").exists());
    }
}
