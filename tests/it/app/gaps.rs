//! The Gaps panel through the real app (kittest, lavapipe): after Assemble it lists the open
//! ends and the corners gap closing inferred; "Leave open" on an inferred corner (a Reject)
//! and Assemble again leaves that corner open, and undo brings the decision back.

use super::press_assemble;
use egui_kittest::kittest::Queryable;
use topogs::app::document::Decision;
use topogs::app::screenshot::harness;
use topogs::assemble::ClosingVerdict;

#[test]
fn an_inferred_corner_can_be_left_open_and_the_decision_undone() {
    let mut h = harness("demo", (960.0, 640.0));
    press_assemble(&mut h);
    let report = h.state().assembly_report().clone();
    let closed: Vec<_> = report.closings.iter().filter(|c| c.closed()).collect();
    assert!(
        !closed.is_empty(),
        "gap closing inferred nothing on the demo: {:?}",
        report.closings
    );
    let model = h.state().document().unwrap().model.clone().unwrap();
    let inferred_before = model.vertices.iter().filter(|v| v.inferred).count();
    assert!(inferred_before > 0, "no inferred vertex in the model");
    h.get_by_label_contains("Gaps:").click();
    h.run_steps(2);
    h.snapshot("gaps_panel");
    // The panel lists the inferred corners first: the first "Leave open" is the first of them.
    let first = closed
        .iter()
        .find(|c| matches!(c.kind, topogs::assemble::ClosingKind::Corner))
        .expect("an inferred corner");
    let triple: [usize; 3] = first.planes.clone().try_into().unwrap();
    h.get_all_by_label("Leave open").next().unwrap().click();
    h.run_steps(2);
    assert_eq!(
        h.state().document().unwrap().decisions.corner(triple),
        Decision::Reject
    );
    press_assemble(&mut h);
    let after = h.state().assembly_report().clone();
    let c = after
        .closings
        .iter()
        .find(|c| c.planes == first.planes)
        .expect("the corner is still a candidate");
    assert_eq!(c.verdict, ClosingVerdict::Rejected);
    let model = h.state().document().unwrap().model.clone().unwrap();
    let inferred_after = model.vertices.iter().filter(|v| v.inferred).count();
    assert!(
        inferred_after < inferred_before,
        "{inferred_after} inferred vertices after leaving one open, {inferred_before} before"
    );
    // The second assembly's model is the last command; the decision is the one before it.
    for _ in 0..2 {
        h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Z);
        h.run_steps(2);
    }
    assert_eq!(
        h.state().document().unwrap().decisions.corner(triple),
        Decision::Auto,
        "undo restores the corner's decision"
    );
}
