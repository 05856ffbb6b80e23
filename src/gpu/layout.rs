//! The host side of the interface between Rust and WGSL, declared so that tests can hold it
//! against the shaders: structs that mirror a WGSL struct field by field ([`gpu_struct!`],
//! which records each field's name, offset and size and where its WGSL struct lives), and
//! named bind-group bindings ([`bindings!`]). The checks (`check`, tests only) parse the text a
//! shader is compiled from with naga and compare. A mirror that drifted used to show up only as
//! wrong numbers on the GPU.
//!
//! Padding is spelled alike on both sides, one 4-byte scalar per member: `_pad0`, `_pad1`, ...

use super::{GpuCaps, ShaderSource};

/// Where a WGSL struct or binding is declared, as the device gets to compile it.
#[derive(Clone, Copy)]
pub enum Wgsl {
    /// `shaders/common.wgsl` after the generated constants: what every stage is assembled with.
    Common,
    /// A compute stage, as [`ShaderSource::assemble`] builds it.
    Stage(&'static ShaderSource),
    /// A shader compiled as it is written (the viewport's blit).
    Verbatim {
        name: &'static str,
        source: &'static str,
    },
}

impl Wgsl {
    pub fn name(&self) -> &'static str {
        match self {
            Wgsl::Common => "common",
            Wgsl::Stage(s) => s.name,
            Wgsl::Verbatim { name, .. } => name,
        }
    }

    /// The text the device compiles where it has `caps`.
    pub fn text(&self, caps: GpuCaps) -> String {
        match self {
            Wgsl::Common => ShaderSource {
                name: "common",
                source: "",
                uses_float_add: false,
            }
            .assemble(caps),
            Wgsl::Stage(s) => s.assemble(caps),
            Wgsl::Verbatim { source, .. } => source.to_string(),
        }
    }
}

/// One field of a Rust struct that mirrors a WGSL one: its name, `offset_of!` and size.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Field {
    pub name: &'static str,
    pub offset: usize,
    pub size: usize,
}

/// A Rust struct's fields and the WGSL struct they mirror.
#[derive(Clone, Copy)]
pub struct StructLayout {
    pub rust: &'static str,
    pub wgsl: &'static str,
    pub shader: Wgsl,
    pub size: usize,
    pub fields: &'static [Field],
}

/// A `#[repr(C)]` Pod struct that mirrors a WGSL struct; implemented by [`gpu_struct!`].
pub trait GpuStruct: bytemuck::Pod {
    const LAYOUT: StructLayout;
}

/// Declares a `#[repr(C)]`, `Clone + Copy + Pod + Zeroable` struct that mirrors the WGSL
/// struct named after `mirrors` in the [`Wgsl`] after `in`, and implements [`GpuStruct`] for
/// it, so that a test can check it with `check::assert_struct`:
///
/// ```ignore
/// gpu_struct! {
///     /// Doc comments and further attributes as on any struct.
///     #[derive(Debug, Default)]
///     pub(crate) struct ScanParams {
///         pub n: u32,
///         pub _pad0: u32,
///     }
///     mirrors ScanParams in Wgsl::Stage(&SCAN)
/// }
/// ```
macro_rules! gpu_struct {
    (
        $(#[$meta:meta])*
        $vis:vis struct $name:ident {
            $( $(#[$fmeta:meta])* $fvis:vis $field:ident : $ty:ty ),* $(,)?
        }
        mirrors $wgsl:ident in $shader:expr
    ) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Clone, Copy, ::bytemuck::Pod, ::bytemuck::Zeroable)]
        $vis struct $name {
            $( $(#[$fmeta])* $fvis $field: $ty, )*
        }

        impl $crate::gpu::layout::GpuStruct for $name {
            const LAYOUT: $crate::gpu::layout::StructLayout = $crate::gpu::layout::StructLayout {
                rust: stringify!($name),
                wgsl: stringify!($wgsl),
                shader: $shader,
                size: ::std::mem::size_of::<$name>(),
                fields: &[$(
                    $crate::gpu::layout::Field {
                        name: stringify!($field),
                        offset: ::std::mem::offset_of!($name, $field),
                        size: ::std::mem::size_of::<$ty>(),
                    },
                )*],
            };
        }
    };
}
pub(crate) use gpu_struct;

/// One `@group(0) @binding(index) var name` of a shader, named once for the host code that
/// binds it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Binding {
    pub name: &'static str,
    pub index: u32,
}

/// Declares a module of one [`Binding`] const per `CONST: wgsl_variable = index` and, in
/// tests, `ALL`, the list that `check::assert_bindings` holds against the shader:
///
/// ```ignore
/// bindings! {
///     /// `shaders/scan.wgsl`.
///     pub(crate) mod scan {
///         PARAMS: params = 0,
///         DATA: data = 1,
///     }
/// }
/// ```
macro_rules! bindings {
    (
        $(#[$meta:meta])*
        $vis:vis mod $module:ident {
            $( $(#[$cmeta:meta])* $konst:ident : $var:ident = $index:literal ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        $vis mod $module {
            $(
                $(#[$cmeta])*
                pub const $konst: $crate::gpu::layout::Binding = $crate::gpu::layout::Binding {
                    name: stringify!($var),
                    index: $index,
                };
            )*
            #[cfg(test)]
            pub const ALL: &[$crate::gpu::layout::Binding] = &[$($konst),*];
        }
    };
}
pub(crate) use bindings;

/// The checks of the Rust mirrors against the WGSL, parsed with naga as the device would
/// compile it on either path of every optional feature.
#[cfg(test)]
pub mod check {
    use super::{Binding, Field, GpuStruct, StructLayout, Wgsl};
    use crate::gpu::GpuCaps;

    /// Every optional path off, then every one on: the assembled text differs between them.
    fn caps_variants() -> [GpuCaps; 2] {
        [false, true].map(|on| GpuCaps {
            float_atomics: on,
            subgroups: on,
            timestamps: on,
            params_in_storage: on,
        })
    }

    fn parse(shader: Wgsl, caps: GpuCaps) -> Result<naga::Module, String> {
        let text = shader.text(caps);
        naga::front::wgsl::parse_str(&text)
            .map_err(|e| format!("{}.wgsl: {}", shader.name(), e.emit_to_string(&text)))
    }

    /// Panics with every difference between `T` and its WGSL struct.
    pub fn assert_struct<T: GpuStruct>() {
        if let Err(e) = struct_layout(&T::LAYOUT) {
            panic!("{e}");
        }
    }

    /// The differences between a Rust struct and its WGSL struct: names in order, offsets,
    /// sizes and the total size.
    pub fn struct_layout(layout: &StructLayout) -> Result<(), String> {
        for caps in caps_variants() {
            let module = parse(layout.shader, caps)?;
            struct_in_module(layout, &module)?;
        }
        Ok(())
    }

    fn struct_in_module(l: &StructLayout, module: &naga::Module) -> Result<(), String> {
        let what = format!(
            "{} (Rust) against struct {} in {}.wgsl",
            l.rust,
            l.wgsl,
            l.shader.name()
        );
        let (handle, members) = module
            .types
            .iter()
            .find_map(|(h, ty)| match &ty.inner {
                naga::TypeInner::Struct { members, .. } if ty.name.as_deref() == Some(l.wgsl) => {
                    Some((h, members))
                }
                _ => None,
            })
            .ok_or_else(|| format!("{what}: the shader declares no struct {}", l.wgsl))?;
        let mut layouter = naga::proc::Layouter::default();
        layouter
            .update(module.to_ctx())
            .map_err(|e| format!("{what}: {e}"))?;
        // naga's offsets already follow WGSL's layout rules, @align and @size included.
        let wgsl: Vec<_> = members
            .iter()
            .map(|m| {
                let name = m.name.as_deref().unwrap_or("?");
                (name, m.offset as usize, layouter[m.ty].size as usize)
            })
            .collect();
        compare_fields(
            &what,
            l.fields,
            &wgsl,
            l.size,
            layouter[handle].size as usize,
        )
    }

    /// Field by field: the first name that differs ends the comparison, as every later field
    /// is then shifted too.
    fn compare_fields(
        what: &str,
        rust: &[Field],
        wgsl: &[(&str, usize, usize)],
        rust_size: usize,
        wgsl_size: usize,
    ) -> Result<(), String> {
        let mut errors = Vec::new();
        for i in 0..rust.len().max(wgsl.len()) {
            match (rust.get(i), wgsl.get(i)) {
                (Some(r), Some(&(name, offset, size))) => {
                    if r.name != name {
                        errors.push(format!(
                            "field {i} is `{}` at offset {} in Rust but `{name}` at offset \
                             {offset} in WGSL",
                            r.name, r.offset
                        ));
                        break;
                    }
                    if r.offset != offset {
                        errors.push(format!(
                            "field `{name}` is at offset {} in Rust but {offset} in WGSL",
                            r.offset
                        ));
                    }
                    if r.size != size {
                        errors.push(format!(
                            "field `{name}` (offset {} in Rust, {offset} in WGSL) is {} bytes in \
                             Rust but {size} in WGSL",
                            r.offset, r.size
                        ));
                    }
                }
                (Some(r), None) => {
                    errors.push(format!(
                        "field {i} `{}` at offset {} in Rust has no WGSL counterpart (the WGSL \
                         struct ends at offset {wgsl_size})",
                        r.name, r.offset
                    ));
                    break;
                }
                (None, Some(&(name, offset, _))) => {
                    errors.push(format!(
                        "field {i} `{name}` at offset {offset} in WGSL has no Rust counterpart \
                         (the Rust struct ends at offset {rust_size})"
                    ));
                    break;
                }
                (None, None) => unreachable!(),
            }
        }
        if rust_size != wgsl_size {
            errors.push(format!(
                "the struct is {rust_size} bytes in Rust but {wgsl_size} in WGSL"
            ));
        }
        if errors.is_empty() {
            Ok(())
        } else {
            Err(format!("{what}:\n  {}", errors.join("\n  ")))
        }
    }

    /// Panics unless the bindings of `shader` are exactly the union of `tables`.
    pub fn assert_bindings(shader: Wgsl, tables: &[&[Binding]]) {
        if let Err(e) = bindings(shader, tables) {
            panic!("{e}");
        }
    }

    /// The differences, both ways, between the bindings `shader` declares and the union of
    /// `tables`: a name on one side only, or one name at two indices.
    pub fn bindings(shader: Wgsl, tables: &[&[Binding]]) -> Result<(), String> {
        let rust = tables.concat();
        for caps in caps_variants() {
            let module = parse(shader, caps)?;
            let wgsl: Vec<(String, u32, u32)> = module
                .global_variables
                .iter()
                .filter_map(|(_, v)| {
                    let b = v.binding?;
                    Some((v.name.clone().unwrap_or_default(), b.group, b.binding))
                })
                .collect();
            compare_bindings(shader.name(), &rust, &wgsl)?;
        }
        Ok(())
    }

    fn compare_bindings(
        shader: &str,
        rust: &[Binding],
        wgsl: &[(String, u32, u32)],
    ) -> Result<(), String> {
        let mut errors = Vec::new();
        for (i, r) in rust.iter().enumerate() {
            if let Some(o) = rust[..i]
                .iter()
                .find(|o| o.name == r.name || o.index == r.index)
            {
                errors.push(format!(
                    "Rust lists `{}` at binding {} and `{}` at binding {}",
                    o.name, o.index, r.name, r.index
                ));
            }
            match wgsl.iter().find(|(name, ..)| name == r.name) {
                None => errors.push(format!(
                    "Rust binds `{}` at binding {}, the shader declares no such variable",
                    r.name, r.index
                )),
                Some((name, group, index)) if (*group, *index) != (0, r.index) => {
                    errors.push(format!(
                        "`{name}` is @group(0) @binding({}) in Rust but @group({group}) \
                         @binding({index}) in WGSL",
                        r.index
                    ))
                }
                Some(_) => {}
            }
        }
        for (name, group, index) in wgsl {
            if !rust.iter().any(|r| r.name == name) {
                errors.push(format!(
                    "WGSL declares `{name}` at @group({group}) @binding({index}), Rust has no \
                     entry for it"
                ));
            }
        }
        if errors.is_empty() {
            Ok(())
        } else {
            Err(format!(
                "bindings of {shader}.wgsl:\n  {}",
                errors.join("\n  ")
            ))
        }
    }

    mod tests {
        use super::*;

        const SOURCE: &str = "
            struct Loose { a: u32, b: vec3<f32> }
            struct Tight { a: u32, b: u32, c: vec2<f32> }
            @group(0) @binding(0) var<uniform> loose: Loose;
            @group(0) @binding(2) var<storage, read> data: array<u32>;
        ";
        const SHADER: Wgsl = Wgsl::Verbatim {
            name: "test",
            source: SOURCE,
        };

        crate::gpu::layout::gpu_struct! {
            #[allow(dead_code)] // only the layout is looked at
            struct Tight {
                a: u32,
                b: u32,
                c: [f32; 2],
            }
            mirrors Tight in SHADER
        }

        // A vec3 is 16-byte aligned in WGSL, 4 in Rust: the classic drift.
        crate::gpu::layout::gpu_struct! {
            #[allow(dead_code)] // only the layout is looked at
            struct Loose {
                a: u32,
                b: [f32; 3],
            }
            mirrors Loose in SHADER
        }

        crate::gpu::layout::gpu_struct! {
            #[allow(dead_code)] // only the layout is looked at
            struct Renamed {
                a: u32,
                x: u32,
                c: [f32; 2],
            }
            mirrors Tight in SHADER
        }

        crate::gpu::layout::gpu_struct! {
            #[allow(dead_code)] // only the layout is looked at
            struct Short {
                a: u32,
                b: u32,
            }
            mirrors Tight in SHADER
        }

        #[test]
        fn a_struct_that_matches_passes() {
            assert_struct::<Tight>();
        }

        #[test]
        fn offsets_sizes_names_and_missing_fields_are_reported() {
            let e = struct_layout(&Loose::LAYOUT).unwrap_err();
            assert!(
                e.contains("Loose (Rust) against struct Loose in test.wgsl")
                    && e.contains("field `b` is at offset 4 in Rust but 16 in WGSL")
                    && e.contains("the struct is 16 bytes in Rust but 32 in WGSL"),
                "{e}"
            );
            let e = struct_layout(&Renamed::LAYOUT).unwrap_err();
            assert!(
                e.contains("field 1 is `x` at offset 4 in Rust but `b` at offset 4 in WGSL"),
                "{e}"
            );
            let e = struct_layout(&Short::LAYOUT).unwrap_err();
            assert!(
                e.contains("field 2 `c` at offset 8 in WGSL has no Rust counterpart"),
                "{e}"
            );
        }

        #[test]
        fn bindings_are_compared_both_ways() {
            let loose = Binding {
                name: "loose",
                index: 0,
            };
            let data = Binding {
                name: "data",
                index: 2,
            };
            bindings(SHADER, &[&[loose], &[data]]).unwrap();
            let e = bindings(SHADER, &[&[loose]]).unwrap_err();
            assert!(
                e.contains("WGSL declares `data` at @group(0) @binding(2), Rust has no entry"),
                "{e}"
            );
            let wrong = Binding { index: 1, ..data };
            let e = bindings(SHADER, &[&[loose, wrong]]).unwrap_err();
            assert!(
                e.contains("`data` is @group(0) @binding(1) in Rust but @group(0) @binding(2)"),
                "{e}"
            );
            let extra = Binding {
                name: "extra",
                index: 3,
            };
            let e = bindings(SHADER, &[&[loose, data, extra]]).unwrap_err();
            assert!(
                e.contains("Rust binds `extra` at binding 3, the shader declares no such"),
                "{e}"
            );
        }
    }
}
