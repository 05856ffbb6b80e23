//! The standard 3DGS PLY layout (what the reference implementation, gsplat, Brush and the
//! common viewers write): one `vertex` element with `x y z`, `f_dc_0..2`, `f_rest_*`
//! (channel-major), `opacity` (logit), `scale_0..2` (log) and `rot_0..3` (w x y z), in ascii or
//! binary little-endian. Other properties (`nx ny nz`, `plane_id`, ...) are skipped, whatever
//! their type. NaN or degenerate Gaussians are dropped on load and counted.

use std::path::Path;

use super::{sh_coeffs, HostGaussians};
use crate::io::{format_err, write_atomic, IoError};

/// What `read_ply` found.
#[derive(Clone, Debug)]
pub struct PlyGaussians {
    pub gaussians: HostGaussians,
    /// Vertices dropped for NaN/infinite values, a zero quaternion or a zero scale.
    pub culled: usize,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn read_le(self, b: &[u8]) -> f64 {
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F64 => f64::from_le_bytes(b[..8].try_into().unwrap()),
        }
    }
}

struct Element {
    name: String,
    count: usize,
    props: Vec<(String, Scalar)>,
    has_list: bool,
}

struct Header {
    binary: bool,
    elements: Vec<Element>,
    body_start: usize,
}

fn parse_header(path: &Path, bytes: &[u8]) -> Result<Header, IoError> {
    let bad = |p: String| format_err(path, format!("not a valid PLY file: {p}"));
    let end = bytes
        .windows(10)
        .position(|w| w == b"end_header")
        .ok_or_else(|| bad("no end_header line".into()))?;
    let mut body_start = end + 10;
    // The header ends with "\n" or "\r\n".
    while body_start < bytes.len() && (bytes[body_start] == b'\r' || bytes[body_start] == b'\n') {
        let nl = bytes[body_start] == b'\n';
        body_start += 1;
        if nl {
            break;
        }
    }
    let text =
        std::str::from_utf8(&bytes[..end]).map_err(|_| bad("the header is not text".into()))?;
    let mut lines = text.lines().map(str::trim);
    if lines.next() != Some("ply") {
        return Err(bad("it does not start with 'ply'".into()));
    }
    let mut binary = None;
    let mut elements: Vec<Element> = Vec::new();
    for line in lines {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            [] | ["comment", ..] | ["obj_info", ..] => {}
            ["format", "ascii", _] => binary = Some(false),
            ["format", "binary_little_endian", _] => binary = Some(true),
            ["format", f, ..] => {
                return Err(format_err(
                    path,
                    format!(
                        "PLY format '{f}' is not supported (use ascii or binary_little_endian)"
                    ),
                ))
            }
            ["element", name, count] => elements.push(Element {
                name: name.to_string(),
                count: count
                    .parse()
                    .map_err(|_| bad(format!("element count '{count}'")))?,
                props: Vec::new(),
                has_list: false,
            }),
            ["property", "list", ..] => {
                elements
                    .last_mut()
                    .ok_or_else(|| bad("property before any element".into()))?
                    .has_list = true
            }
            ["property", ty, name] => {
                let s = Scalar::parse(ty)
                    .ok_or_else(|| bad(format!("unknown property type '{ty}'")))?;
                elements
                    .last_mut()
                    .ok_or_else(|| bad("property before any element".into()))?
                    .props
                    .push((name.to_string(), s));
            }
            _ => return Err(bad(format!("unexpected header line '{line}'"))),
        }
    }
    let binary = binary.ok_or_else(|| bad("no format line".into()))?;
    Ok(Header {
        binary,
        elements,
        body_start,
    })
}

/// More Gaussians than any scene this tool trains (a 3DGS capture has a few million).
pub const MAX_VERTICES: usize = 50_000_000;

/// Reads 3DGS Gaussians from a PLY file.
pub fn read_ply(path: &Path) -> Result<PlyGaussians, IoError> {
    let bytes = std::fs::read(path).map_err(|e| format_err(path, e.to_string()))?;
    let h = parse_header(path, &bytes)?;
    let vi = h
        .elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| format_err(path, "no 'vertex' element: not a Gaussian splat PLY"))?;
    if h.elements[..vi]
        .iter()
        .any(|e| e.has_list || e.count > 0 && !h.binary)
    {
        return Err(format_err(
            path,
            "elements before 'vertex' are not supported",
        ));
    }
    let v = &h.elements[vi];
    if v.has_list {
        return Err(format_err(
            path,
            "the vertex element has a list property; not a Gaussian splat PLY",
        ));
    }
    let col = |name: &str| v.props.iter().position(|(n, _)| n == name);
    let need = |name: &str| {
        col(name).ok_or_else(|| format_err(path, format!("missing vertex property '{name}' (expected the 3DGS layout: x y z f_dc_0..2 f_rest_* opacity scale_0..2 rot_0..3)")))
    };
    let pos = [need("x")?, need("y")?, need("z")?];
    let dc = [need("f_dc_0")?, need("f_dc_1")?, need("f_dc_2")?];
    let opacity = need("opacity")?;
    let scale = [need("scale_0")?, need("scale_1")?, need("scale_2")?];
    let rot = [
        need("rot_0")?,
        need("rot_1")?,
        need("rot_2")?,
        need("rot_3")?,
    ];
    let mut rest = Vec::new();
    while let Some(c) = col(&format!("f_rest_{}", rest.len())) {
        rest.push(c);
    }
    let coeffs = rest.len() / 3 + 1;
    let degree = (0..=3).find(|&d| sh_coeffs(d) == coeffs && rest.len() % 3 == 0).ok_or_else(|| {
        format_err(path, format!("{} f_rest properties do not make an SH degree of 0 to 3 (expected 0, 9, 24 or 45)", rest.len()))
    })?;

    // Decode the vertex table into rows of f64. The header's count is checked against the
    // file's size and a sane maximum before anything is allocated: a corrupt or hostile
    // header claiming 4e9 vertices must be an error, not an abort on allocation.
    let np = v.props.len();
    if v.count > MAX_VERTICES {
        return Err(format_err(
            path,
            format!(
                "the header claims {} vertices, more than the {MAX_VERTICES} this reader takes",
                v.count
            ),
        ));
    }
    let overflow = || format_err(path, "element sizes overflow");
    let row: usize = v.props.iter().map(|p| p.1.size()).sum();
    let mut skip = 0usize;
    for e in &h.elements[..vi] {
        let size = e
            .count
            .checked_mul(e.props.iter().map(|p| p.1.size()).sum::<usize>())
            .ok_or_else(overflow)?;
        skip = skip.checked_add(size).ok_or_else(overflow)?;
    }
    let start = h.body_start.checked_add(skip).ok_or_else(overflow)?;
    // At least a digit and a separator per ascii value.
    let need_bytes = v
        .count
        .checked_mul(if h.binary { row } else { 2 * np })
        .ok_or_else(overflow)?;
    let have = bytes
        .len()
        .saturating_sub(if h.binary { start } else { h.body_start });
    if have < need_bytes {
        return Err(format_err(
            path,
            format!(
                "truncated: {} vertices need {}{need_bytes} bytes of data, the file has {have}",
                v.count,
                if h.binary { "" } else { "at least " },
            ),
        ));
    }
    let mut table = vec![0.0f64; v.count * np];
    if h.binary {
        let mut o = start;
        for r in 0..v.count {
            for (c, (_, ty)) in v.props.iter().enumerate() {
                table[r * np + c] = ty.read_le(&bytes[o..]);
                o += ty.size();
            }
        }
    } else {
        let body = std::str::from_utf8(&bytes[h.body_start..])
            .map_err(|_| format_err(path, "the ascii body is not text"))?;
        let mut lines = body.lines().filter(|l| !l.trim().is_empty());
        for r in 0..v.count {
            let line = lines.next().ok_or_else(|| {
                format_err(
                    path,
                    format!("truncated: vertex {r} of {} is missing", v.count),
                )
            })?;
            let vals: Vec<&str> = line.split_whitespace().collect();
            if vals.len() != np {
                return Err(format_err(
                    path,
                    format!(
                        "vertex {r} has {} values, the header declares {np}",
                        vals.len()
                    ),
                ));
            }
            for (c, s) in vals.iter().enumerate() {
                table[r * np + c] = s
                    .parse()
                    .map_err(|_| format_err(path, format!("vertex {r}: '{s}' is not a number")))?;
            }
        }
    }

    let mut g = HostGaussians {
        sh_degree: degree,
        ..Default::default()
    };
    let k = coeffs - 1;
    for r in 0..v.count {
        let at = |c: usize| table[r * np + c] as f32;
        g.means.push(pos.map(at));
        g.quats.push(rot.map(at));
        g.log_scales.push(scale.map(at));
        g.logit_opacities.push(at(opacity));
        g.sh.extend(dc.map(at));
        for j in 0..k {
            for ch in 0..3 {
                g.sh.push(at(rest[ch * k + j]));
            }
        }
    }
    let culled = g.cull_invalid();
    Ok(PlyGaussians {
        gaussians: g,
        culled,
    })
}

/// Writes Gaussians in the standard binary 3DGS layout (with zero `nx ny nz`, which some
/// viewers expect) plus any `extra` float properties (e.g. `plane_id`), atomically.
pub fn write_ply(path: &Path, g: &HostGaussians, extra: &[(&str, &[f32])]) -> Result<(), IoError> {
    let coeffs = g.coeffs();
    let k = coeffs - 1;
    let mut names: Vec<String> = [
        "x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    names.extend((0..3 * k).map(|i| format!("f_rest_{i}")));
    names.extend(
        [
            "opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3",
        ]
        .iter()
        .map(|s| s.to_string()),
    );
    for (name, values) in extra {
        if values.len() != g.len() {
            return Err(format_err(
                path,
                format!(
                    "property '{name}' has {} values for {} Gaussians",
                    values.len(),
                    g.len()
                ),
            ));
        }
        names.push(name.to_string());
    }
    let mut out = format!(
        "ply\nformat binary_little_endian 1.0\ncomment written by topogs\nelement vertex {}\n",
        g.len()
    )
    .into_bytes();
    for n in &names {
        out.extend_from_slice(format!("property float {n}\n").as_bytes());
    }
    out.extend_from_slice(b"end_header\n");
    for i in 0..g.len() {
        let sh = &g.sh[i * coeffs * 3..(i + 1) * coeffs * 3];
        let mut row: Vec<f32> = Vec::with_capacity(names.len());
        row.extend(g.means[i]);
        row.extend([0.0; 3]);
        row.extend(&sh[..3]);
        for ch in 0..3 {
            row.extend((1..coeffs).map(|j| sh[j * 3 + ch]));
        }
        row.push(g.logit_opacities[i]);
        row.extend(g.log_scales[i]);
        row.extend(g.quats[i]);
        row.extend(extra.iter().map(|(_, v)| v[i]));
        for v in row {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    write_atomic(path, &out)
}
