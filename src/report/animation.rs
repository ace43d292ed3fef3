//! Animated stick figure of one runner's full stride (issue 16): the simulated
//! half cycle mirrored to a full stride (MODEL.md 3.7, [`symmetry::full_stride`]),
//! drawn with the model's forward kinematics ([`Multibody::skeleton`]), with the
//! ground reaction force of each foot as an arrow from its centre of pressure.
//! Several solutions (e.g. two materials) are drawn side by side in one SVG.
//!
//! The SVG animates itself with SMIL `<animate>` elements (no script), so it plays
//! inside an `<img>` of the report and in any browser. The view follows the pelvis
//! (a treadmill view: ground ticks move backwards at the running speed), so that
//! the panels stay comparable frame by frame. Every panel plays its own stride over
//! the same display time, so the panels are in phase even when their stride
//! durations differ (the caption states the durations).

use super::doc::Document;
use super::sections::Section;
use crate::model::multibody::{Multibody, Skeleton};
use crate::model::params::{NQ, NX};
use crate::model::symmetry;
use anyhow::{Result, ensure};
use std::fmt::Write;

/// One solution's half cycle, nodes 0…N, as stored by the solve stage.
pub struct StrideMotion<'a> {
    /// Panel title (e.g. the material's name).
    pub label: String,
    /// The runner's multibody model (segment lengths and contact points).
    pub model: Multibody,
    /// States x_0…x_N (MODEL.md 3.4).
    pub half: &'a [[f64; NX]],
    /// Half-cycle duration T [s].
    pub duration: f64,
    /// Per foot (right, left): horizontal and vertical GRF [N] at nodes 0…N.
    pub grf: [[&'a [f64]; 2]; 2],
    /// Per foot: centre-of-pressure x [m] at nodes 0…N.
    pub cop_x: [&'a [f64]; 2],
    /// Body weight M g [N], for the arrow scale.
    pub body_weight: f64,
}

/// Drawing settings.
#[derive(Debug, Clone, Copy)]
pub struct AnimationOptions {
    /// Display time of one stride relative to the real stride time.
    pub slowdown: f64,
    /// Arrow length of a force of one body weight [m in the drawing].
    pub bw_length_m: f64,
    /// Pixels per metre.
    pub px_per_m: f64,
}

impl Default for AnimationOptions {
    fn default() -> Self {
        // 4× slower: a real stride (≈ 0.7 s) is too fast to follow; 0.25 m per BW keeps
        // a 3.5 BW peak (MODEL.md 8.9 plausibility band) inside the panel.
        AnimationOptions { slowdown: 4.0, bw_length_m: 0.25, px_per_m: 150.0 }
    }
}

/// One drawn frame of a panel, in metres relative to the pelvis (x) and ground (y).
struct Frame {
    skeleton: Skeleton,
    /// Per foot: arrow base (CoP on the ground) and force in BW.
    grf: [([f64; 2], [f64; 2]); 2],
    /// Forward position of the pelvis [m] (moves the ground ticks).
    pelvis_x: f64,
}

/// Frames 0…2N of the full stride: the half cycle, then its mirror image moved
/// forward by vT, with the feet swapped (the right foot of the second half is the
/// left foot of the first).
fn stride_frames(m: &StrideMotion<'_>) -> Result<Vec<Frame>> {
    let n1 = m.half.len();
    ensure!(n1 >= 2, "{}: a half cycle needs at least 2 nodes, has {n1}", m.label);
    for s in m.grf.iter().flatten().chain(m.cop_x.iter()) {
        ensure!(s.len() == n1, "{}: GRF series of {} nodes for {n1} states", m.label, s.len());
    }
    let stride = symmetry::full_stride(m.half);
    let shift = m.half[n1 - 1][symmetry::TRANSLATED_STATE] - m.half[0][symmetry::TRANSLATED_STATE];
    let frames = stride
        .iter()
        .enumerate()
        .map(|(k, x)| {
            let q: [f64; NQ] = std::array::from_fn(|j| x[j]);
            let skeleton = m.model.skeleton(&q);
            // node k of the stride is node i of the half cycle, feet swapped in the second half
            let (i, second) = if k < n1 { (k, false) } else { (k + 1 - n1, true) };
            let grf = std::array::from_fn(|foot| {
                let src = if second { 1 - foot } else { foot };
                let f = [m.grf[src][0][i] / m.body_weight, m.grf[src][1][i] / m.body_weight];
                let cop = m.cop_x[src][i] + if second { shift } else { 0.0 };
                // with no load the CoP is undefined (0/0): draw from the heel
                let cop = if cop.is_finite() { cop } else { skeleton.legs[foot].heel[0] };
                ([cop, 0.0], f)
            });
            Frame { skeleton, grf, pelvis_x: x[symmetry::TRANSLATED_STATE] }
        })
        .collect();
    Ok(frames)
}

/// Panel geometry in metres relative to the pelvis: x from −X_BACK to X_FRONT,
/// y from −Y_BELOW to Y_ABOVE.
const X_BACK: f64 = 1.1;
const X_FRONT: f64 = 1.1;
const Y_BELOW: f64 = 0.1;
const Y_ABOVE: f64 = 1.95;
/// Space above each panel for its title [px].
const TITLE_PX: f64 = 34.0;
/// Distance of the ground ticks [m].
const TICK_M: f64 = 0.25;
/// Leg colours (right, left).
const LEG_COLOURS: [&str; 2] = ["#c0392b", "#2e6fb5"];
/// GRF arrow colours (right, left): darker than the legs, so that an arrow along
/// the shank stays visible.
const GRF_COLOURS: [&str; 2] = ["#6e1a12", "#12385f"];

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// Pixel coordinates of a point (metres, pelvis-relative x) in a panel with origin `ox`.
struct View {
    ox: f64,
    s: f64,
}

impl View {
    fn px(&self, p: [f64; 2], pelvis_x: f64) -> (f64, f64) {
        (self.ox + (p[0] - pelvis_x + X_BACK) * self.s, TITLE_PX + (Y_ABOVE - p[1]) * self.s)
    }
    fn points(&self, pts: &[[f64; 2]], pelvis_x: f64) -> String {
        let v: Vec<String> = pts
            .iter()
            .map(|&p| {
                let (x, y) = self.px(p, pelvis_x);
                format!("{x:.1},{y:.1}")
            })
            .collect();
        v.join(" ")
    }
}

/// A polyline whose points follow `frames` (first frame as the static value).
fn animated_polyline(out: &mut String, style: &str, frames: &[String], dur: f64) {
    let _ = writeln!(
        out,
        "<polyline {style} points=\"{}\"><animate attributeName=\"points\" dur=\"{dur:.3}s\" repeatCount=\"indefinite\" values=\"{}\"/></polyline>",
        frames[0],
        frames.join(";")
    );
}

/// The arrow of a force `f` [BW] from `base`, as polyline points (shaft and head);
/// a force below 1 % BW collapses to a point, so unloaded feet show no arrow.
fn arrow(base: [f64; 2], f: [f64; 2], bw_length_m: f64) -> Vec<[f64; 2]> {
    let tip = [base[0] + f[0] * bw_length_m, base[1] + f[1] * bw_length_m];
    let len = (f[0] * f[0] + f[1] * f[1]).sqrt() * bw_length_m;
    if len < 0.01 * bw_length_m {
        return vec![base; 5];
    }
    let (ux, uy) = ((tip[0] - base[0]) / len, (tip[1] - base[1]) / len);
    let head = (0.06f64).min(0.4 * len);
    let side = |sgn: f64| [tip[0] - head * ux + sgn * 0.5 * head * uy, tip[1] - head * uy - sgn * 0.5 * head * ux];
    vec![base, tip, side(1.0), tip, side(-1.0)]
}

/// The animated SVG of `panels` side by side under `title`.
pub fn stride_svg(title: &str, panels: &[StrideMotion<'_>], opt: &AnimationOptions) -> Result<String> {
    ensure!(!panels.is_empty(), "no stride to draw");
    let s = opt.px_per_m;
    let panel_w = (X_BACK + X_FRONT) * s;
    let panel_h = (Y_BELOW + Y_ABOVE) * s;
    let (width, height) = (panel_w * panels.len() as f64, TITLE_PX + panel_h + 40.0);
    let mean_stride = panels.iter().map(|p| 2.0 * p.duration).sum::<f64>() / panels.len() as f64;
    let dur = opt.slowdown * mean_stride;
    let mut out = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width:.0}\" height=\"{height:.0}\" viewBox=\"0 0 {width:.0} {height:.0}\" font-family=\"sans-serif\">\n<title>{}</title>\n<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n",
        esc(title)
    );
    for (k, p) in panels.iter().enumerate() {
        let frames = stride_frames(p)?;
        let v = View { ox: k as f64 * panel_w, s };
        let _ = writeln!(
            out,
            "<clipPath id=\"panel{k}\"><rect x=\"{:.1}\" y=\"{TITLE_PX:.1}\" width=\"{panel_w:.1}\" height=\"{panel_h:.1}\"/></clipPath>",
            v.ox
        );
        let _ = write!(
            out,
            "<text x=\"{:.1}\" y=\"22\" text-anchor=\"middle\" font-size=\"16\">{} (stride {:.3} s)</text>\n<g clip-path=\"url(#panel{k})\">\n",
            v.ox + 0.5 * panel_w,
            esc(&p.label),
            2.0 * p.duration
        );
        // ground line and ticks that move back as the runner moves forward
        let (gx0, gy) = v.px([-X_BACK, 0.0], 0.0);
        let _ = writeln!(
            out,
            "<line x1=\"{gx0:.1}\" y1=\"{gy:.1}\" x2=\"{:.1}\" y2=\"{gy:.1}\" stroke=\"#555\" stroke-width=\"1.5\"/>",
            gx0 + panel_w
        );
        let shifts: Vec<String> =
            frames.iter().map(|f| format!("{:.1},0", -(f.pelvis_x.rem_euclid(TICK_M)) * s)).collect();
        let _ = write!(
            out,
            "<g><animateTransform attributeName=\"transform\" type=\"translate\" dur=\"{dur:.3}s\" repeatCount=\"indefinite\" values=\"{}\"/>",
            shifts.join(";")
        );
        let n_ticks = ((X_BACK + X_FRONT) / TICK_M).ceil() as usize + 2;
        for t in 0..n_ticks {
            let (x, y) = v.px([-X_BACK + t as f64 * TICK_M, 0.0], 0.0);
            let _ = write!(
                out,
                "<line x1=\"{x:.1}\" y1=\"{y:.1}\" x2=\"{:.1}\" y2=\"{:.1}\" stroke=\"#999\"/>",
                x - 6.0,
                y + 8.0
            );
        }
        out += "</g>\n";
        // trunk and head
        let trunk: Vec<String> =
            frames.iter().map(|f| v.points(&[f.skeleton.hip, f.skeleton.shoulder], f.pelvis_x)).collect();
        animated_polyline(
            &mut out,
            "fill=\"none\" stroke=\"#222\" stroke-width=\"5\" stroke-linecap=\"round\"",
            &trunk,
            dur,
        );
        let head_r = 0.11;
        let heads: Vec<(f64, f64)> = frames
            .iter()
            .map(|f| {
                let (h, sh) = (f.skeleton.hip, f.skeleton.shoulder);
                let l = ((sh[0] - h[0]).powi(2) + (sh[1] - h[1]).powi(2)).sqrt().max(1e-9);
                let c = [sh[0] + (sh[0] - h[0]) / l * head_r * 1.2, sh[1] + (sh[1] - h[1]) / l * head_r * 1.2];
                v.px(c, f.pelvis_x)
            })
            .collect();
        let cx: Vec<String> = heads.iter().map(|c| format!("{:.1}", c.0)).collect();
        let cy: Vec<String> = heads.iter().map(|c| format!("{:.1}", c.1)).collect();
        let _ = writeln!(
            out,
            "<circle cx=\"{}\" cy=\"{}\" r=\"{:.1}\" fill=\"none\" stroke=\"#222\" stroke-width=\"3\"><animate attributeName=\"cx\" dur=\"{dur:.3}s\" repeatCount=\"indefinite\" values=\"{}\"/><animate attributeName=\"cy\" dur=\"{dur:.3}s\" repeatCount=\"indefinite\" values=\"{}\"/></circle>",
            cx[0],
            cy[0],
            head_r * s,
            cx.join(";"),
            cy.join(";")
        );
        // legs (left behind right) and their GRF arrows
        for foot in [1, 0] {
            let leg: Vec<String> = frames
                .iter()
                .map(|f| {
                    let l = &f.skeleton.legs[foot];
                    v.points(&[f.skeleton.hip, l.knee, l.ankle, l.heel, l.ball, l.ankle], f.pelvis_x)
                })
                .collect();
            let style = format!(
                "fill=\"none\" stroke=\"{}\" stroke-width=\"4\" stroke-linejoin=\"round\" stroke-linecap=\"round\"",
                LEG_COLOURS[foot]
            );
            animated_polyline(&mut out, &style, &leg, dur);
        }
        for foot in [1, 0] {
            let arrows: Vec<String> = frames
                .iter()
                .map(|f| v.points(&arrow(f.grf[foot].0, f.grf[foot].1, opt.bw_length_m), f.pelvis_x))
                .collect();
            let style =
                format!("fill=\"none\" stroke=\"{}\" stroke-width=\"3\" stroke-linejoin=\"round\"", GRF_COLOURS[foot]);
            animated_polyline(&mut out, &style, &arrows, dur);
        }
        out += "</g>\n";
    }
    let legend_y = TITLE_PX + panel_h + 16.0;
    let _ = write!(
        out,
        "<text x=\"8\" y=\"{legend_y:.1}\" font-size=\"12\" fill=\"#333\"><tspan fill=\"{}\">right leg</tspan>, <tspan fill=\"{}\">left leg</tspan>; arrows: GRF of each foot from its centre of pressure, 1 BW = {:.0} cm</text>\n<text x=\"8\" y=\"{:.1}\" font-size=\"12\" fill=\"#333\">full stride (half cycle + mirror), played {}× slower than real time</text>\n</svg>\n",
        LEG_COLOURS[0],
        LEG_COLOURS[1],
        opt.bw_length_m * 100.0,
        legend_y + 16.0,
        opt.slowdown
    );
    Ok(out)
}

/// The strides of one tracked subject's runner at one W (one panel per solution).
pub struct SubjectStride<'a> {
    pub subject: i64,
    pub runner: String,
    pub w: f64,
    pub panels: Vec<StrideMotion<'a>>,
    /// Solve item keys behind the panels, in panel order.
    pub item_keys: Vec<String>,
}

/// File name of a subject's animation.
pub fn stride_file(subject: i64) -> String {
    format!("stride_S{subject:03}.svg")
}

/// The report section "The motion": one animated SVG per subject.
pub fn motion_section(strides: &[SubjectStride<'_>], opt: &AnimationOptions) -> Result<Section> {
    let mut d = Document::new("");
    d.h(2, "The motion: one stride of each subject's default runner");
    if strides.is_empty() {
        d.p("No default runner was solved at this W, so there is nothing to animate.");
        return Ok(Section { blocks: d.blocks, files: Vec::new() });
    }
    d.p(&format!(
        "Stick figures of the simulated stride (the half cycle and its left/right mirror image, MODEL.md 3.7), \
         drawn with the model's own forward kinematics from the solution's coordinates; the view follows the \
         pelvis. Arrows are the ground reaction force of each foot from its centre of pressure \
         (1 BW = {:.0} cm). Each panel plays one stride of its own duration over the same display time \
         ({}× slower than the mean stride), so the panels stay in phase.",
        opt.bw_length_m * 100.0,
        opt.slowdown
    ));
    let mut files = Vec::new();
    for st in strides {
        let names: Vec<&str> = st.panels.iter().map(|p| p.label.as_str()).collect();
        let title = format!("{} at W = {}: {}", st.runner, st.w, names.join(" vs "));
        let svg = stride_svg(&title, &st.panels, opt)?;
        let file = stride_file(st.subject);
        d.figure(&file, &format!("{title} (items {}).", st.item_keys.join(", ")));
        files.push((file, svg.into_bytes()));
    }
    Ok(Section { blocks: d.blocks, files })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::params::ModelDefaults;
    use crate::model::symmetry::mirror_state;

    fn model() -> Multibody {
        Multibody::new(&ModelDefaults::builtin().default_model(
            1.8,
            75.0,
            crate::contact::law::paper_tab2("soft").unwrap(),
        ))
    }

    /// A periodic half cycle: legs swinging in opposite phase, pelvis moving at 3.5 m/s.
    fn half_cycle(n: usize, t: f64) -> Vec<[f64; NX]> {
        let mut half: Vec<[f64; NX]> = (0..n)
            .map(|i| {
                let ph = std::f64::consts::PI * i as f64 / n as f64;
                let mut x = [0.0; NX];
                x[0] = 3.5 * t * i as f64 / n as f64;
                x[1] = 0.95;
                x[3] = 0.4 * ph.cos();
                x[6] = -0.4 * ph.cos();
                x[4] = -0.3;
                x[7] = -0.6;
                x
            })
            .collect();
        let mut last = mirror_state(&half[0]);
        last[0] += 3.5 * t;
        half.push(last);
        half
    }

    #[test]
    fn skeleton_keeps_the_segment_lengths() {
        let mb = model();
        let q = [0.3, 0.9, 0.1, 0.5, -0.8, 0.2, -0.3, -0.1, -0.2];
        let sk = mb.skeleton(&q);
        let d = |a: [f64; 2], b: [f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        assert!((d(sk.hip, sk.shoulder) - mb.hat.length).abs() < 1e-12);
        for l in &sk.legs {
            assert!((d(sk.hip, l.knee) - mb.thigh.length).abs() < 1e-12);
            assert!((d(l.knee, l.ankle) - mb.shank.length).abs() < 1e-12);
        }
        assert_eq!(sk.hip, [0.3, 0.9]);
        // the contact points are the ones the contact model uses
        let c = mb.contacts(&q, &[0.0; NQ]);
        assert_eq!(
            [sk.legs[0].heel, sk.legs[0].ball, sk.legs[1].heel, sk.legs[1].ball],
            [c[0].p, c[1].p, c[2].p, c[3].p]
        );
    }

    #[test]
    fn second_half_swaps_the_feet_and_moves_the_cop_by_vt() {
        let (n, t) = (4, 0.35);
        let half = half_cycle(n, t);
        let fy_r: Vec<f64> = (0..=n).map(|i| 100.0 * i as f64).collect();
        let fy_l: Vec<f64> = vec![7.0; n + 1];
        let fx = vec![0.0; n + 1];
        let cop_r: Vec<f64> = (0..=n).map(|i| 0.01 * i as f64).collect();
        let cop_l = vec![0.5; n + 1];
        let m = StrideMotion {
            label: "a".into(),
            model: model(),
            half: &half,
            duration: t,
            grf: [[&fx, &fy_r], [&fx, &fy_l]],
            cop_x: [&cop_r, &cop_l],
            body_weight: 100.0,
        };
        let f = stride_frames(&m).unwrap();
        assert_eq!(f.len(), 2 * n + 1);
        assert_eq!(f[2].grf[0].1, [0.0, 2.0]);
        // stride node n + 2 = mirrored half node 2: right foot shows the left foot's force
        assert_eq!(f[n + 2].grf[0].1, [0.0, 0.07]);
        assert_eq!(f[n + 2].grf[1].1, [0.0, 2.0]);
        assert!((f[n + 2].grf[1].0[0] - (0.02 + 3.5 * t)).abs() < 1e-12);
        // mirrored posture: the right leg of node n + i is the left leg of node i
        let d = f[n + 1].skeleton.legs[0].knee[0] - f[n + 1].pelvis_x;
        assert!((d - (f[1].skeleton.legs[1].knee[0] - f[1].pelvis_x)).abs() < 1e-12);
        let short = StrideMotion { cop_x: [&cop_r[..2], &cop_l], ..m };
        assert!(stride_frames(&short).is_err());
    }

    #[test]
    fn svg_animates_every_panel_over_the_full_stride_without_script() {
        let (n, t) = (6, 0.34);
        let half = half_cycle(n, t);
        let fy: Vec<f64> = (0..=n).map(|i| 2000.0 * (i as f64 / n as f64)).collect();
        let fx = vec![-50.0; n + 1];
        let cop = vec![0.1; n + 1];
        let panel = |label: &str, duration: f64| StrideMotion {
            label: label.into(),
            model: model(),
            half: &half,
            duration,
            grf: [[&fx, &fy], [&fx, &fy]],
            cop_x: [&cop, &cop],
            body_weight: 736.0,
        };
        let svg =
            stride_svg("S001 <default>", &[panel("control", t), panel("soft", 0.36)], &AnimationOptions::default())
                .unwrap();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert!(!svg.contains("<script"));
        assert!(
            svg.contains("S001 &lt;default&gt;") && svg.contains("control (stride 0.680 s)") && svg.contains("soft")
        );
        // per panel: trunk, 2 legs, 2 arrows (points) + head (cx, cy) + ticks
        assert_eq!(svg.matches("attributeName=\"points\"").count(), 2 * 5);
        assert_eq!(svg.matches("<animate").count(), 2 * 8);
        // every animation has one value per stride node (2N + 1)
        for chunk in svg.split("values=\"").skip(1) {
            let vals = &chunk[..chunk.find('"').unwrap()];
            assert_eq!(vals.split(';').count(), 2 * n + 1, "{vals}");
        }
        // both panels play in the same display time: 4 × the mean stride
        assert!(svg.contains(&format!("dur=\"{:.3}s\"", 4.0 * (t + 0.36))));
        assert!(stride_svg("x", &[], &AnimationOptions::default()).is_err());
    }
}
