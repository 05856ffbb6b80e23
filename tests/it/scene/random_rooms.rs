//! The generated rooms `random:SEED`: a seed always draws the same spec, the specs are valid
//! and cover every footprint, prior and camera path kind, small versions generate with ground
//! truth, `SceneSpec::resolve` takes `random:SEED` and refuses a bad seed by name, and `synth`
//! writes the spec it drew beside the dataset.

use std::collections::HashSet;

use topogs::scene::synthetic::random::{self, Footprint, Priors, CAMERA_PATHS};
use topogs::scene::synthetic::{self, SceneSpec};

#[test]
fn a_seed_draws_the_same_spec_every_time() {
    for seed in [0, 7, 12345, u64::MAX] {
        let a = random::random_spec(seed);
        let b = random::random_spec(seed);
        assert_eq!(a, b, "random:{seed}");
        assert_eq!(a.name, format!("random:{seed}"));
        // Through JSON too, as a benchmark writes the spec beside its results.
        let text = serde_json::to_string(&a).unwrap();
        assert_eq!(serde_json::from_str::<SceneSpec>(&text).unwrap(), a);
    }
    assert_ne!(random::random_spec(1), random::random_spec(2));
}

#[test]
fn sixty_four_seeds_validate_and_cover_every_kind() {
    let (mut footprints, mut priors, mut paths) = (HashSet::new(), HashSet::new(), HashSet::new());
    let mut sizes = HashSet::new();
    for seed in 0..64 {
        let room = random::random_room(seed);
        let s = &room.spec;
        s.validate()
            .unwrap_or_else(|e| panic!("random:{seed} is invalid: {e}"));
        assert_eq!(Priors::of(&s.priors), room.priors, "random:{seed}");
        assert!((2.3..=3.2).contains(&s.room.height), "random:{seed}");
        assert!(s.boxes.len() <= 12, "random:{seed}");
        let c = &s.cameras;
        assert!((8..=16).contains(&c.count), "random:{seed}");
        assert_eq!(c.width * 3, c.height * 4, "random:{seed}: not 4:3");
        assert!((256..=640).contains(&c.width), "random:{seed}");
        assert!((55.0..=75.0).contains(&c.fov_deg), "random:{seed}");
        if c.layout == "handheld" {
            assert!((0.3..=1.5).contains(&s.priors.pose_noise_deg));
            assert!((0.01..=0.04).contains(&s.priors.pose_noise_m));
        } else {
            assert_eq!(s.priors.pose_noise_deg, 0.0, "random:{seed}");
        }
        if room.priors == Priors::Sensor {
            assert!(!s.priors.normals && !s.priors.masks, "random:{seed}");
        }
        let summary = room.summary();
        assert_eq!(random::random_summary(s).as_deref(), Some(summary.as_str()));
        assert!(summary.contains(room.footprint.name()), "{summary}");
        footprints.insert(room.footprint);
        priors.insert(room.priors);
        paths.insert(c.layout.clone());
        sizes.insert(c.width);
    }
    for f in Footprint::ALL {
        assert!(footprints.contains(&f), "no {f:?} room in 64 seeds");
    }
    for p in Priors::ALL {
        assert!(priors.contains(&p), "no {p:?} priors in 64 seeds");
    }
    for l in CAMERA_PATHS {
        assert!(paths.contains(l), "no {l} camera path in 64 seeds");
    }
    assert!(
        sizes.contains(&256) && sizes.contains(&320),
        "sizes {sizes:?}"
    );
    assert_eq!(
        random::random_summary(&SceneSpec::builtin("demo").unwrap()),
        None
    );
}

/// Small versions of the first seeds with each camera path generate, with ground truth.
#[test]
fn small_rooms_generate_with_ground_truth() {
    let mut done = HashSet::new();
    for seed in 0..64 {
        let mut spec = random::random_spec(seed);
        if !done.insert(spec.cameras.layout.clone()) {
            continue;
        }
        spec.cameras.count = 3;
        spec.cameras.width = 64;
        spec.cameras.height = 48;
        let d = synthetic::generate(&spec)
            .unwrap_or_else(|e| panic!("random:{seed} does not generate: {e}"));
        assert_eq!(d.views.len(), 3);
        let gt = d.gt.as_ref().unwrap();
        assert!(
            gt.model.planes.len() >= 6 && gt.model.edges.len() >= 12,
            "random:{seed}: {} planes, {} edges",
            gt.model.planes.len(),
            gt.model.edges.len()
        );
        assert!(gt.model.validate().is_ok(), "random:{seed}");
        // Every view sees the room: most pixels have a plane and a depth.
        for (v, ids) in d.views.iter().zip(&gt.plane_ids) {
            let ids = ids.as_ref().unwrap();
            let seen = ids.iter().filter(|&&p| p >= 0).count();
            assert!(seen * 10 >= ids.len() * 9, "random:{seed} {}", v.name);
        }
        if done.len() == CAMERA_PATHS.len() {
            break;
        }
    }
    assert_eq!(done.len(), CAMERA_PATHS.len());
}

#[test]
fn resolve_takes_random_seed_and_names_a_bad_one() {
    let s = SceneSpec::resolve("random:7").unwrap();
    assert_eq!(s, random::random_spec(7));
    for bad in ["random:x", "random:", "random:-3"] {
        let e = SceneSpec::resolve(bad).unwrap_err().to_string();
        assert!(e.contains(bad) && e.contains("seed"), "{e}");
        // Every command that opens a dataset (reconstruct, init, gui) takes the name too.
        let e = topogs::scene::Dataset::open(bad).unwrap_err().to_string();
        assert!(e.contains(bad) && e.contains("seed"), "{e}");
    }
}

/// `synth random:SEED` prints the draw and writes the spec beside the dataset; synthesizing
/// that scene.json again gives the same images.
#[test]
fn synth_writes_the_drawn_spec_and_it_draws_the_same_room() {
    // A small room among the first seeds, so that the test renders little.
    let seed = (0..64)
        .find(|&s| random::random_spec(s).cameras.width == 256)
        .expect("a 256x192 room in 64 seeds");
    let name = format!("random:{seed}");
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let stdout =
        crate::support::stdout_of(crate::support::topogs(["synth", &name, "--out"]).arg(&a));
    let summary = random::random_room(seed).summary();
    assert!(stdout.contains(&format!("{name}: {summary}")), "{stdout}");
    let spec_file = a.join("scene.json");
    let written: SceneSpec =
        serde_json::from_str(&std::fs::read_to_string(&spec_file).unwrap()).unwrap();
    assert_eq!(written, random::random_spec(seed));
    crate::support::succeeds(
        crate::support::topogs(["synth", spec_file.to_str().unwrap(), "--out"]).arg(&b),
    );
    let first = |root: &std::path::Path| {
        let mut names: Vec<_> = std::fs::read_dir(root.join("images"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        names.sort();
        std::fs::read(&names[0]).unwrap()
    };
    assert_eq!(
        first(&a),
        first(&b),
        "the same spec renders the same first image"
    );
}
