use super::*;

#[test]
fn ticks_are_round_and_cover_the_range() {
    let t = linear_ticks(-0.27, 0.27);
    assert_eq!(t, vec![-0.2, -0.1, 0.0, 0.1, 0.2]);
    assert_eq!(fmt_tick(0.1), "0.1");
    assert_eq!(fmt_tick(2.0e-5), "2e-5");
    assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0, 5.0], 0.25), 2.0);
}

#[test]
fn a_figure_is_one_svg_document_with_every_panel() {
    let panel = Panel {
        title: "a <title> & more".into(),
        log_y: true,
        marks: vec![
            Mark::Line {
                points: vec![[0.0, 1.0], [1.0, 10.0], [2.0, 0.0]],
                color: BLUE,
                width: 1.0,
                dashed: false,
            },
            Mark::BoxPlot {
                x: 1.0,
                half_width: 0.2,
                values: vec![1.0, 2.0, 3.0],
                color: RED,
            },
        ],
        ..Panel::default()
    };
    let svg = figure(&[panel.clone(), panel], 2, 300.0, 200.0);
    assert!(svg.starts_with("<?xml"));
    assert!(svg.trim_end().ends_with("</svg>"));
    assert_eq!(svg.matches("<path").count(), 2);
    assert!(svg.contains("a &lt;title&gt; &amp; more"));
    assert!(!svg.contains("NaN") && !svg.contains("inf"));
}
