//! The figures from a synthetic recording: a bang-zero-bang landing (Table 1 of the paper) with a
//! safety hold in the middle, written through the Sink as the recorder would.

#![allow(clippy::unwrap_used)]

use perch_ipc::{BodyPose, Law, MocapFrame, Phase, SafetyState, Setpoint, Topic, Verdict};
use perch_mcap::{plot, plot::figure_height, PlotError, Sink, SinkConfig};
use std::path::{Path, PathBuf};

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("perch-plot-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Writes ~16 s: 2 s positioning, the landing (with a 0.6 s hold at t = 3 s), touchdown, landed.
fn synthetic_landing(dir: &Path) -> PathBuf {
    let cfg = SinkConfig {
        output_dir: dir.to_path_buf(),
        rotate_per_landing: false,
        ..Default::default()
    };
    let mut sink = Sink::create(&cfg, "plot").expect("sink");
    let t0: u64 = 1_000_000_000_000;
    let (d_t, dt) = (-1.5, 0.01);
    let (mut z, mut dz) = (1.5_f64, 0.0_f64);
    let (mut zf, mut dzf) = (1.5_f64, 0.0_f64); // measured: a lagging follower
    let (mut sp_seq, mut fr_seq, mut vd_seq) = (0, 0, 0);
    let mut phase = Phase::Positioning;
    let mut landed_at = None;
    for k in 0..1600u64 {
        let t = k as f64 * dt - 2.0;
        let hold = (3.0..3.6).contains(&t);
        let mut u = 0.0;
        if t >= 0.0 && landed_at.is_none() {
            phase = if hold { Phase::Hold } else { Phase::Landing };
            if hold {
                dz = 0.0;
            } else {
                // bang-zero-bang: accelerate to -0.3 m/s, brake at 0.1 m/s² on the switching curve
                u = if z <= dz * dz / (2.0 * 0.1) + 0.005 {
                    0.1
                } else if dz > -0.3 {
                    -0.1
                } else {
                    0.0
                };
                dz = (dz + u * dt).max(-0.3);
                z = (z + dz * dt).max(0.0);
            }
            if z <= 0.02 {
                phase = Phase::Touchdown;
                landed_at = Some(t);
            }
        } else if let Some(ta) = landed_at {
            phase = if t > ta + 1.0 {
                Phase::Landed
            } else {
                Phase::Touchdown
            };
            dz = 0.0;
        }
        // the follower tracks the reference with a lag
        let a = 4.0 * (z - zf) + 3.0 * (dz - dzf);
        dzf += a * dt;
        zf += dzf * dt;
        let ns = t0 + k * 10_000_000;
        let h_tf = 0.04 + 0.03 * (t * 1.3).sin().abs();
        let pose = |d: f64, v: f64| BodyPose {
            position: [0.0, 0.0, d],
            velocity: [0.0, 0.0, v],
            quat_wxyz: [1.0, 0.0, 0.0, 0.0],
            valid: 1,
            ..Default::default()
        };
        fr_seq += 1;
        let frame = MocapFrame {
            seq: fr_seq,
            publish_ns: ns + 1_000_000,
            bodies: [pose(d_t, 0.0), pose(d_t - zf, -dzf)],
            ..Default::default()
        };
        sink.record(Topic::Frame, &frame, 0).expect("frame");
        if k % 2 == 0 {
            sp_seq += 1;
            let mut sp = Setpoint {
                seq: sp_seq,
                publish_ns: ns + 2_000_000,
                phase: phase as u8,
                law: Law::BangZeroBang as u8,
                ..Default::default()
            };
            sp.reference.z_r = z;
            sp.reference.dz_r = dz;
            sp.reference.u = u;
            sp.vehicles[0].position = [0.0, 0.0, d_t];
            sp.vehicles[1].position = [0.0, 0.0, d_t - z];
            sp.vehicles[1].velocity = [0.0, 0.0, -dz];
            sp.vehicles[1].accel = [0.0, 0.0, -u];
            sink.record(Topic::Setpoint, &sp, 0).expect("setpoint");
            vd_seq += 1;
            let v = Verdict {
                seq: vd_seq,
                publish_ns: ns + 3_000_000,
                h_tf: if hold { 0.5 * zf + 0.12 } else { h_tf },
                h_b: 0.5 * zf + 0.1,
                z_r: zf,
                state: if hold {
                    SafetyState::Hold
                } else {
                    SafetyState::Safe
                } as u8,
                ..Default::default()
            };
            sink.record(Topic::Verdict, &v, 0).expect("verdict");
        }
    }
    let totals = sink.finish();
    assert_eq!(totals.missing, 0);
    totals.files[0].clone()
}

/// Pixels close to `c` (within 40 per channel).
fn count_near(img: &image::RgbImage, c: [u8; 3]) -> usize {
    img.pixels()
        .filter(|p| (0..3).all(|i| (p.0[i] as i32 - c[i] as i32).abs() < 40))
        .count()
}

#[test]
fn plots_of_a_synthetic_landing_exist_have_their_size_and_show_the_curves() {
    let dir = tmpdir("landing");
    let mcap = synthetic_landing(&dir.join("rec"));
    let out = dir.join("plots");
    let t = std::time::Instant::now();
    let summary = plot(&mcap, &out).expect("plot");
    println!("plotted in {:?}: {summary:#?}", t.elapsed());
    assert_eq!(summary.law, Some(Law::BangZeroBang));
    assert!(summary.skipped.is_empty(), "{:?}", summary.skipped);
    let names: Vec<_> = summary
        .figures
        .iter()
        .map(|f| f.path.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "cone.png",
            "reference.png",
            "relative.png",
            "absolute.png",
            "track.png"
        ]
    );
    let track = image::open(&summary.figures[4].path)
        .expect("a valid PNG")
        .to_rgb8();
    assert_eq!(track.dimensions(), (1200, 800));
    // the window: from 2 s before the landing start to 3 s after touchdown/landed
    assert!(
        (summary.window_s.0 + 2.0).abs() < 0.05,
        "{:?}",
        summary.window_s
    );
    assert!(
        summary.window_s.1 > 8.0 && summary.window_s.1 < 14.0,
        "{:?}",
        summary.window_s
    );
    let panels = [1, 3, 2, 3];
    for (f, n) in summary.figures.iter().zip(panels) {
        let img = image::open(&f.path).expect("a valid PNG").to_rgb8();
        assert_eq!(
            img.dimensions(),
            (1200, figure_height(n)),
            "{}",
            f.path.display()
        );
        assert_eq!((f.width, f.height), img.dimensions());
        let total = (img.width() * img.height()) as usize;
        let white = count_near(&img, [255, 255, 255]);
        let blue = count_near(&img, [20, 70, 200]);
        let red = count_near(&img, [210, 40, 30]);
        println!(
            "{}: {}x{}, non-white {:.1} %, blue {blue} px, red {red} px",
            f.path.display(),
            img.width(),
            img.height(),
            100.0 * (total - white) as f64 / total as f64
        );
        assert!(
            total - white > total / 50,
            "{} is nearly blank",
            f.path.display()
        );
        // every figure has a measured or reference curve in blue or red
        assert!(blue + red > 800, "{}: curves missing", f.path.display());
    }
    // the hold is marked on the cone figure (red bar, 0.8 over white)
    let cone = image::open(&summary.figures[0].path).unwrap().to_rgb8();
    assert!(count_near(&cone, [227, 75, 75]) > 300, "hold bar missing");
}

#[test]
fn a_recording_without_the_needed_topics_is_a_clear_error() {
    let dir = tmpdir("empty");
    let cfg = SinkConfig {
        output_dir: dir.clone(),
        ..Default::default()
    };
    let sink = Sink::create(&cfg, "plot").expect("sink");
    let file = sink.finish().files[0].clone();
    let e = plot(&file, &dir.join("plots")).unwrap_err();
    assert!(matches!(e, PlotError::NoData { .. }), "{e}");
    assert!(e.to_string().contains("nothing to plot"), "{e}");
    let e = plot(&dir.join("missing.mcap"), &dir.join("plots")).unwrap_err();
    assert!(e.to_string().contains("missing.mcap"), "{e}");
}
