use super::*;
use crate::view::ViewModel;
use proto::v1::RejectedInput;

#[test]
fn only_refusals_of_our_own_samples_are_shown() {
    let notice = |sender: &str| {
        RejectedInput {
            key: "skillctl/lwr/joystick".into(),
            reason: "joystick/not_in_control".into(),
            origin_sender: sender.into(),
            detail: "held by op-1".into(),
            ..Default::default()
        }
        .encode_to_vec()
    };
    let mine = refusal_for(&notice("op-2"), "op-2").unwrap();
    assert_eq!(
        mine.to_string(),
        "refused by the service: joystick/not_in_control (held by op-1)"
    );
    assert_eq!(refusal_for(&notice("op-3"), "op-2"), None);
    assert_eq!(refusal_for(&[0xff, 0xff, 0xff], "op-2"), None);
    let mut view = ViewModel::new("lwr", "op-2");
    view.on_refusal(mine, 10.0);
    assert!(view.status_line(11.0).ends_with("(held by op-1)"));
    assert!(!view.status_line(13.0).contains("refused"));
}

#[test]
fn a_stream_that_could_not_hold_its_rate_says_so() {
    let report = |published, skipped| StreamReport {
        published,
        skipped,
        elapsed_s: 25.0,
        ..StreamReport::default()
    };
    // 1000 Hz asked, a 1 ms timer: about half the due samples skipped.
    let note = report(11805, 13195).rate_note().expect("a note");
    assert!(
        note.contains("13195 of 25000") && note.contains("472 Hz"),
        "{note}"
    );
    // A late wake-up now and then is not worth a note.
    assert_eq!(report(1250, 3).rate_note(), None);
    assert_eq!(report(0, 0).rate_note(), None);
}
