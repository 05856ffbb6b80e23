//! The Optimize settings window, clicked through in the real app: every setting is changed
//! by its widget and then seen where it acts: the built trainer's configuration (length, pose
//! refinement), the structure settings the trainer thread reports using (what L_topo reads,
//! merging), the trainer's share of the time, the viewport's render budget, and what
//! Assemble reads.

use egui::accesskit::Role;
use egui_kittest::kittest::Queryable;
use egui_kittest::Harness;
use topogs::app::screenshot::harness;
use topogs::app::TopoApp;
use topogs::observe::Observe;

const SIZE: (f32, f32) = (1400.0, 1000.0);

fn wait_for(h: &mut Harness<'static, TopoApp>, what: &str, done: impl Fn(&TopoApp) -> bool) {
    let start = std::time::Instant::now();
    while !done(h.state()) {
        assert!(
            start.elapsed().as_secs() < 300,
            "timed out waiting for {what} ({:?}, {:?})",
            h.state().training().state,
            h.state().error()
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
        h.step();
    }
}

#[test]
fn every_optimize_setting_reaches_what_it_sets() {
    let mut h = harness("demo", SIZE);
    h.get_by_role_and_label(Role::SpinButton, "iterations")
        .set_value_accesskit(40.0);
    h.run_steps(2);
    h.get_by_label("Settings").click();
    h.run_steps(2);
    assert!(
        h.state_mut().view_state().optimize_settings,
        "the Settings button opens the window"
    );
    // A new window lays itself out unseen in its first frames.
    h.run_steps(4);
    h.get_by_label("Refine camera poses").click();
    h.get_by_label("boundaries re-observed at stage 2").click();
    h.run_steps(1);
    h.get_by_label("initialization's structure").click();
    h.run_steps(1);
    for (label, value) in [
        ("max angle (deg)", 7.5),
        ("max depth step (share of depth)", 0.02),
        ("min shared boundary (px)", 55.0),
        ("seen apart (x fit residual)", 2.5),
    ] {
        h.get_by_role_and_label(Role::SpinButton, label)
            .set_value_accesskit(value);
        h.run_steps(1);
    }
    h.get_by_role_and_label(Role::Slider, "training share while the view moves")
        .set_value_accesskit(0.5);
    h.get_by_role_and_label(Role::Slider, "viewport render budget (ms)")
        .set_value_accesskit(40.0);
    h.run_steps(2);
    // Closed again, so that it covers no button.
    h.get_by_label("Settings").click();
    h.run_steps(2);
    h.get_by_label("Start").click();
    h.run_steps(2);
    wait_for(&mut h, "the trainer to be built and report", |a| {
        a.training().built.is_some() && a.training().applied_structure.is_some()
    });
    let t = h.state().training();
    let built = t.built.as_ref().unwrap();
    assert_eq!(built.iters, 40);
    assert!(built.pose_refine, "pose refinement reached the trainer");
    let s = t.applied_structure.clone().unwrap();
    assert_eq!(s.topo_observe, Observe::Trained);
    assert_eq!(s.observe, Observe::Init);
    assert_eq!(s.merge.max_angle_deg, 7.5);
    assert_eq!(s.merge.max_gap_rel, 0.02);
    assert_eq!(s.merge.min_boundary_px, 55);
    assert_eq!(s.merge.seen_apart_rms, 2.5);
    assert!(s.merge.enabled);
    assert!((t.policy.interaction.share() - 0.5).abs() < 1e-6);
    assert_eq!(
        h.state_mut().view_state().render_budget,
        std::time::Duration::from_millis(40)
    );
    // Structure settings reach a running trainer too.
    h.get_by_label("Settings").click();
    h.run_steps(4);
    h.get_by_label("Merge duplicate planes").click();
    h.run_steps(1);
    wait_for(&mut h, "the trainer to take the merge switch", |a| {
        a.training()
            .applied_structure
            .as_ref()
            .is_some_and(|s| !s.merge.enabled)
    });
    // L_topo re-observed at stage 2 (iteration 26 of 40): the run passes it and finishes.
    wait_for(&mut h, "the run to finish", |a| {
        a.training().state == topogs::app::RunState::Finished
    });
    // Assemble from initialization's structure: no re-observation of the trained model.
    super::press_assemble(&mut h);
    let doc = h.state().document().unwrap();
    assert!(doc.model.is_some(), "{:?}", h.state().error());
    assert!(
        doc.observed.is_none(),
        "Assemble read initialization's structure"
    );
}
