// Presents the rasterizer's forward image ([H*W][8] f32: r g b depth nx ny nz alpha) inside the
// app's viewport rect, in one of the render modes, over a background; or (mode 3) an image the
// CPU path already shaded and sized, one packed RGBA8 word a pixel. Reads the storage buffer directly so that no texture is
// uploaded per frame.

struct Blit {
    width: u32,
    height: u32,
    mode: u32,
    srgb_target: u32,
    depth_near: f32,
    depth_far: f32,
    _pad0: f32,
    _pad1: f32,
}

@group(0) @binding(0) var<uniform> u: Blit;
@group(0) @binding(1) var<storage, read> img: array<f32>;

struct VsOut {
    @builtin(position) pos: vec4<f32>,
    @location(0) uv: vec2<f32>,
}

// One triangle covering the viewport; uv runs 0..1 across the viewport rect.
@vertex
fn vs_main(@builtin(vertex_index) i: u32) -> VsOut {
    let uv = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u));
    var o: VsOut;
    o.pos = vec4<f32>(uv.x * 2.0 - 1.0, 1.0 - uv.y * 2.0, 0.0, 1.0);
    o.uv = uv;
    return o;
}

// A compact approximation of the turbo colormap, readable for depth.
fn turbo(t: f32) -> vec3<f32> {
    let r = 0.1357 + t * (4.5974 - t * (42.3277 - t * (130.5887 - t * (150.5666 - t * 58.1375))));
    let g = 0.0914 + t * (2.1856 + t * (4.8052 - t * (14.0195 - t * (4.2109 + t * 2.7747))));
    let b = 0.1067 + t * (12.5925 - t * (60.1097 - t * (109.0745 - t * (88.5066 - t * 26.8183))));
    return clamp(vec3<f32>(r, g, b), vec3<f32>(0.0), vec3<f32>(1.0));
}

@fragment
fn fs_main(in: VsOut) -> @location(0) vec4<f32> {
    let x = min(u32(in.uv.x * f32(u.width)), u.width - 1u);
    let y = min(u32(in.uv.y * f32(u.height)), u.height - 1u);
    if (u.mode == 3u) {
        var rgb = unpack4x8unorm(bitcast<u32>(img[y * u.width + x])).rgb;
        if (u.srgb_target == 1u) {
            rgb = pow(rgb, vec3<f32>(2.2));
        }
        return vec4<f32>(rgb, 1.0);
    }
    let base = (y * u.width + x) * 8u;
    let a = clamp(img[base + 7u], 0.0, 1.0);
    var c = vec3<f32>(img[base], img[base + 1u], img[base + 2u]);
    if (u.mode == 1u) {
        let t = clamp((img[base + 3u] - u.depth_near) / max(u.depth_far - u.depth_near, 1e-6), 0.0, 1.0);
        c = turbo(1.0 - t) * a;
    } else if (u.mode == 2u) {
        let n = vec3<f32>(img[base + 4u], img[base + 5u], img[base + 6u]) / max(a, 1e-6);
        c = (n * 0.5 + vec3<f32>(0.5)) * a;
    }
    // Composited colours carry alpha already (no background is added by the rasterizer).
    var out = clamp(c, vec3<f32>(0.0), vec3<f32>(1.0)) + vec3<f32>(0.07, 0.075, 0.09) * (1.0 - a);
    if (u.srgb_target == 1u) {
        out = pow(out, vec3<f32>(2.2));
    }
    return vec4<f32>(out, 1.0);
}
