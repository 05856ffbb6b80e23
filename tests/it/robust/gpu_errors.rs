//! Device errors (issue 16 item 7): what wgpu reports outside any error scope (a buffer past
//! the device's limit, as a huge PLY or densification asks for) is an error the caller gets,
//! never wgpu's default panic; the CLI prints it as one line. The limit is set low on purpose
//! with `TOPOGS_GPU_MAX_BUFFER_BYTES`.

use crate::support;

use topogs::gpu::{GpuContext, GpuOptions};

#[test]
fn a_buffer_past_the_device_limit_is_an_error_from_wait_not_a_panic() {
    let ctx = GpuContext::headless(GpuOptions::default()).expect("a GPU adapter (lavapipe in CI)");
    assert!(ctx.wait().is_ok());
    let too_big = ctx.device.limits().max_buffer_size + 256;
    let _b = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("too big"),
        size: too_big,
        usage: wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    });
    let e = ctx
        .wait()
        .expect_err("the validation error comes back")
        .to_string();
    assert!(e.starts_with("GPU error") && e.contains("too big"), "{e}");
    // Sticky: work built on an invalid buffer is not trusted later either.
    assert!(ctx.wait().is_err());
}

#[test]
fn rendering_a_ply_larger_than_the_gpu_allows_is_a_one_line_error() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    topogs::scene::synthetic::generate(&support::small_spec("demo_room", 1, 32, 24))
        .unwrap()
        .save(&data)
        .unwrap();
    let n = 20_000;
    let g = topogs::splat::HostGaussians {
        means: (0..n)
            .map(|i| [(i % 100) as f32 * 0.05, 1.0, 1.0])
            .collect(),
        quats: vec![[1.0, 0.0, 0.0, 0.0]; n],
        log_scales: vec![[-3.0; 3]; n],
        logit_opacities: vec![1.0; n],
        sh: vec![0.3; n * 3],
        sh_degree: 0,
    };
    let ply = dir.path().join("big.ply");
    topogs::splat::ply::write_ply(&ply, &g, &[]).unwrap();
    let run = |limit: Option<&str>| {
        let mut c = support::topogs(["render", "--ply", ply.to_str().unwrap()]);
        c.args(["--dataset", data.to_str().unwrap(), "--view", "0"])
            .args(["--out", dir.path().join("r.png").to_str().unwrap()]);
        if let Some(l) = limit {
            c.env(topogs::gpu::MAX_BUFFER_ENV, l);
        }
        c.output().unwrap()
    };
    // Without the limit it renders: the failure below is the limit's doing.
    let ok = run(None);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    // 64 KiB: the 20000 Gaussians' 240 KB of means alone do not fit.
    let out = run(Some("65536"));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "rendered with a 64 KiB buffer limit");
    assert!(!stderr.contains("panicked"), "{stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    assert!(
        lines[0].starts_with("error: ") && lines[0].contains("GPU"),
        "{stderr}"
    );
}
