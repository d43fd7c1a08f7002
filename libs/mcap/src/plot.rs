//! The paper's figures from a recording (Giuri et al., Figs. 2 and 5-10), as PNG files.
//!
//! | file | paper | what |
//! | --- | --- | --- |
//! | `cone.png` | Fig. 2 | H_tf (eq. 27) and the cone H_b(z_r) (eq. 28) over time, from the verdicts |
//! | `reference.png` | Figs. 5, 8 | u, dz_r^o, z_r^o: the relative set-points, from the setpoints |
//! | `relative.png` | Figs. 6, 9 | measured dz_r, z_r (mocap: z_r = D_t - D_f, dz_r = vD_t - vD_f) against dz_r^o, z_r^o |
//! | `absolute.png` | Figs. 7, 10 | the follower's vertical velocity and position set-points vD_f^o, D_f^o (NED), with the measured ones |
//! | `track.png` | - | the ground track of both vehicles (N against E, mocap), the landing's start and the touchdown marked: a carrier in motion (`[guidance.carrier]`) and the follower over it |
//!
//! Every panel has t [s] from the start of the landing (the first setpoint in phase `landing`;
//! the first message when there is none), labelled axes with units and a legend; the setpoint
//! phases are shaded bands and the safety holds (verdict Hold or Abort) red bars along the
//! bottom of each panel. Text is drawn with DejaVu Sans embedded in the binary (plotters'
//! `ab_glyph` feature): no system fonts, fontconfig or freetype needed.
//!
//! ```no_run
//! let summary = perch_mcap::plot("landing.mcap".as_ref(), "plots".as_ref()).unwrap();
//! for f in &summary.figures { println!("{}", f.path.display()); }
//! ```

use crate::read::{read_recording, ReadError, RecordedMessage, Recording};
use perch_ipc::{Law, Phase, SafetyState};
use plotters::coord::Shift;
use plotters::prelude::*;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Width of every figure, pixels.
pub const WIDTH: u32 = 1200;
/// Height of one panel, pixels (a figure of n panels is n times this plus its title).
pub const PANEL_HEIGHT: u32 = 360;
const TITLE_HEIGHT: u32 = 50;

/// The height of a figure of `panels` panels.
pub fn figure_height(panels: u32) -> u32 {
    TITLE_HEIGHT + panels * PANEL_HEIGHT
}

/// Which part of the recording to draw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Window {
    /// The first landing: from `before_s` before the first setpoint in `landing` to `after_s`
    /// after the phase leaves landing/hold/touchdown (the whole file when it has no landing).
    Landing {
        /// Seconds before.
        before_s: f64,
        /// Seconds after.
        after_s: f64,
    },
    /// The whole recording.
    All,
}

/// Options of [`plot_with`].
#[derive(Debug, Clone, PartialEq)]
pub struct PlotOptions {
    /// The time window (default: the landing, 2 s before, 3 s after).
    pub window: Window,
    /// Added to the measured z_r = D_t - D_f, metres (default 0): -(platform height +
    /// gear offset) of `[guidance]` makes it gear-to-platform, as guidance's z_r^o.
    pub z_r_offset_m: f64,
}

impl Default for PlotOptions {
    fn default() -> Self {
        Self {
            window: Window::Landing {
                before_s: 2.0,
                after_s: 3.0,
            },
            z_r_offset_m: 0.0,
        }
    }
}

/// One figure written.
#[derive(Debug, Clone, PartialEq)]
pub struct PlottedFigure {
    /// The PNG file.
    pub path: PathBuf,
    /// Its title.
    pub title: String,
    /// Its size, pixels.
    pub width: u32,
    /// Its size, pixels.
    pub height: u32,
}

/// What [`plot`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct PlotSummary {
    /// The figures, in the paper's order.
    pub figures: Vec<PlottedFigure>,
    /// Figures not drawn, with the reason (e.g. no verdicts in the recording).
    pub skipped: Vec<(String, String)>,
    /// The law of the landing (from the setpoints), if known.
    pub law: Option<Law>,
    /// The window drawn, seconds relative to the landing start (t = 0).
    pub window_s: (f64, f64),
}

/// Plotting failed.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The recording could not be read.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The recording has none of the messages the figures need.
    #[error("{path}: nothing to plot: no setpoints, verdicts or mocap frames in the recording")]
    NoData {
        /// The recording.
        path: PathBuf,
    },
    /// The output directory could not be created.
    #[error("cannot create the plot directory {dir}: {cause}")]
    OutDir {
        /// The directory.
        dir: PathBuf,
        /// The OS's reason.
        cause: std::io::Error,
    },
    /// Drawing or writing a figure failed.
    #[error("cannot draw {figure}: {cause}")]
    Draw {
        /// The PNG file.
        figure: PathBuf,
        /// plotters' reason.
        cause: String,
    },
}

/// Writes the paper's figures of the recording `mcap_path` into `out_dir` (created if
/// missing) with the default [`PlotOptions`]. This is what `perch plot FILE --out DIR` calls.
pub fn plot(mcap_path: &Path, out_dir: &Path) -> Result<PlotSummary, PlotError> {
    plot_with(mcap_path, out_dir, &PlotOptions::default())
}

/// [`plot`] with options.
pub fn plot_with(
    mcap_path: &Path,
    out_dir: &Path,
    opts: &PlotOptions,
) -> Result<PlotSummary, PlotError> {
    let rec = read_recording(mcap_path)?;
    if let Some(t) = &rec.truncated {
        tracing::warn!(path = %mcap_path.display(), "the recording is truncated ({t}); plotting what it holds");
    }
    let data = Data::extract(&rec, opts);
    if data.setpoints.is_empty() && data.verdicts.is_empty() && data.frames.is_empty() {
        return Err(PlotError::NoData {
            path: mcap_path.to_path_buf(),
        });
    }
    std::fs::create_dir_all(out_dir).map_err(|cause| PlotError::OutDir {
        dir: out_dir.to_path_buf(),
        cause,
    })?;
    register_fonts();
    let mut summary = PlotSummary {
        figures: Vec::new(),
        skipped: Vec::new(),
        law: data.law,
        window_s: data.window,
    };
    let law = data
        .law
        .map_or("unknown law".to_string(), |l| l.to_string());
    let figs: [(&str, String, Vec<Panel>, &str); 4] = [
        (
            "cone.png",
            format!("Horizontal distance and safety cone (paper Fig. 2), {law}"),
            data.cone_panels(),
            "verdicts",
        ),
        (
            "reference.png",
            format!(
                "Relative acceleration, velocity and position set-points (paper Figs. 5, 8), {law}"
            ),
            data.reference_panels(),
            "setpoints",
        ),
        (
            "relative.png",
            format!("Relative velocity and position, measured and set (paper Figs. 6, 9), {law}"),
            data.relative_panels(),
            "setpoints and mocap frames",
        ),
        (
            "absolute.png",
            format!("Follower velocity and position set-points, NED (paper Figs. 7, 10), {law}"),
            data.absolute_panels(),
            "setpoints",
        ),
    ];
    for (file, title, panels, needs) in figs {
        if panels
            .iter()
            .all(|p| p.lines.iter().all(|l| l.pts.is_empty()))
        {
            summary
                .skipped
                .push((file.to_string(), format!("no {needs} in the window")));
            continue;
        }
        let path = out_dir.join(file);
        let height = figure_height(panels.len() as u32);
        draw_figure(&path, &title, &panels, &data).map_err(|cause| PlotError::Draw {
            figure: path.clone(),
            cause,
        })?;
        summary.figures.push(PlottedFigure {
            path,
            title,
            width: WIDTH,
            height,
        });
    }
    let track = out_dir.join("track.png");
    match draw_track(
        &track,
        &format!("Ground track of both vehicles (mocap), {law}"),
        &data,
    ) {
        Ok(true) => summary.figures.push(PlottedFigure {
            path: track,
            title: format!("Ground track of both vehicles (mocap), {law}"),
            width: WIDTH,
            height: TRACK_HEIGHT,
        }),
        Ok(false) => summary.skipped.push((
            "track.png".to_string(),
            "no mocap frames in the window".to_string(),
        )),
        Err(cause) => {
            return Err(PlotError::Draw {
                figure: track,
                cause,
            })
        }
    }
    Ok(summary)
}

fn register_fonts() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let ok = plotters::style::register_font(
            "sans-serif",
            FontStyle::Normal,
            dejavu::sans::regular(),
        )
        .is_ok()
            && plotters::style::register_font("sans-serif", FontStyle::Bold, dejavu::sans::bold())
                .is_ok();
        if !ok {
            tracing::error!("the embedded DejaVu Sans font could not be loaded");
        }
    });
}

// ---------------------------------------------------------------- data

#[derive(Debug, Clone, Copy)]
struct Sp {
    t: f64,
    u: f64,
    dz_r: f64,
    z_r: f64,
    phase: u8,
    d_f: f64,
    vd_f: f64,
    ad_f: f64,
    d_t: f64,
}

#[derive(Debug, Clone, Copy)]
struct Vd {
    t: f64,
    h_tf: f64,
    h_b: f64,
    state: u8,
}

#[derive(Debug, Clone, Copy)]
struct Fr {
    t: f64,
    z_r: f64,
    dz_r: f64,
    d_f: f64,
    vd_f: f64,
    /// N, E of the target and of the follower (NaN when either is not tracked).
    ne: [[f64; 2]; 2],
}

#[derive(Debug, Clone)]
struct Span {
    t0: f64,
    t1: f64,
    label: &'static str,
    color: RGBColor,
}

struct Data {
    setpoints: Vec<Sp>,
    verdicts: Vec<Vd>,
    frames: Vec<Fr>,
    law: Option<Law>,
    window: (f64, f64),
    phases: Vec<Span>,
    holds: Vec<Span>,
    has_landing: bool,
}

fn sorted(m: &[RecordedMessage]) -> Vec<&RecordedMessage> {
    let mut v: Vec<&RecordedMessage> = m.iter().collect();
    v.sort_by_key(|m| m.log_ns);
    v
}

fn num(v: &Value, ptr: &str) -> f64 {
    v.pointer(ptr).and_then(Value::as_f64).unwrap_or(f64::NAN)
}

fn byte(v: &Value, ptr: &str) -> u8 {
    v.pointer(ptr)
        .and_then(Value::as_u64)
        .map_or(u8::MAX, |b| b.min(255) as u8)
}

fn phase_style(p: u8) -> Option<(&'static str, RGBColor)> {
    match Phase::try_from(p).ok()? {
        Phase::Idle => None,
        Phase::Positioning => Some(("positioning", RGBColor(150, 150, 150))),
        Phase::Ready => Some(("ready", RGBColor(120, 190, 120))),
        Phase::Landing => Some(("landing", RGBColor(90, 150, 230))),
        Phase::Hold => Some(("hold (phase)", RGBColor(240, 170, 40))),
        Phase::Touchdown => Some(("touchdown", RGBColor(40, 170, 90))),
        Phase::Landed => Some(("landed", RGBColor(20, 110, 50))),
        Phase::Abort => Some(("abort (phase)", RGBColor(200, 60, 200))),
    }
}

fn runs<T>(items: &[T], t: impl Fn(&T) -> f64, key: impl Fn(&T) -> u8) -> Vec<(f64, f64, u8)> {
    let mut out: Vec<(f64, f64, u8)> = Vec::new();
    for (i, it) in items.iter().enumerate() {
        let k = key(it);
        let ti = t(it);
        let tn = items.get(i + 1).map_or(ti, &t);
        match out.last_mut() {
            Some(last) if last.2 == k => last.1 = tn,
            _ => out.push((ti, tn, k)),
        }
    }
    out
}

impl Data {
    fn extract(rec: &Recording, opts: &PlotOptions) -> Self {
        let sp_msgs = rec.messages("/guidance/setpoint");
        let vd_msgs = rec.messages("/safety/verdict");
        let fr_msgs = rec.messages("/mocap/frame");
        let first = [sp_msgs, vd_msgs, fr_msgs]
            .iter()
            .filter_map(|m| m.iter().map(|m| m.log_ns).min())
            .min()
            .unwrap_or(0);
        let last = [sp_msgs, vd_msgs, fr_msgs]
            .iter()
            .filter_map(|m| m.iter().map(|m| m.log_ns).max())
            .max()
            .unwrap_or(0);
        let sp_msgs = sorted(sp_msgs);
        let vd_msgs = sorted(vd_msgs);
        let fr_msgs = sorted(fr_msgs);
        let landing = Phase::Landing as u8;
        let in_landing =
            |p: u8| p == landing || p == Phase::Hold as u8 || p == Phase::Touchdown as u8;
        let start = sp_msgs
            .iter()
            .find(|m| byte(&m.value, "/phase") == landing)
            .map(|m| m.log_ns);
        let t0 = start.unwrap_or(first);
        let secs = |ns: u64| (ns as f64 - t0 as f64) / 1e9;
        let law = start
            .and_then(|s| sp_msgs.iter().find(|m| m.log_ns == s))
            .or(sp_msgs.first())
            .and_then(|m| Law::try_from(byte(&m.value, "/law")).ok());
        let window = match (opts.window, start) {
            (Window::Landing { before_s, after_s }, Some(s)) => {
                let end = sp_msgs
                    .iter()
                    .filter(|m| m.log_ns > s)
                    .find(|m| !in_landing(byte(&m.value, "/phase")))
                    .map_or(last, |m| m.log_ns);
                (
                    (-before_s).max(secs(first)),
                    (secs(end) + after_s).min(secs(last)),
                )
            }
            _ => (secs(first), secs(last)),
        };
        let inside = |t: f64| t >= window.0 && t <= window.1;
        let setpoints: Vec<Sp> = sp_msgs
            .iter()
            .map(|m| {
                let v = &m.value;
                Sp {
                    t: secs(m.log_ns),
                    u: num(v, "/reference/u"),
                    dz_r: num(v, "/reference/dz_r"),
                    z_r: num(v, "/reference/z_r"),
                    phase: byte(v, "/phase"),
                    d_f: num(v, "/vehicles/1/position/2"),
                    vd_f: num(v, "/vehicles/1/velocity/2"),
                    ad_f: num(v, "/vehicles/1/accel/2"),
                    d_t: num(v, "/vehicles/0/position/2"),
                }
            })
            .filter(|s| inside(s.t))
            .collect();
        let verdicts: Vec<Vd> = vd_msgs
            .iter()
            .map(|m| Vd {
                t: secs(m.log_ns),
                h_tf: num(&m.value, "/h_tf"),
                h_b: num(&m.value, "/h_b"),
                state: byte(&m.value, "/state"),
            })
            .filter(|s| inside(s.t))
            .collect();
        let frames: Vec<Fr> = fr_msgs
            .iter()
            .map(|m| {
                let v = &m.value;
                let valid = byte(v, "/bodies/0/valid") == 1 && byte(v, "/bodies/1/valid") == 1;
                let nan = |x: f64| if valid { x } else { f64::NAN };
                let (d_t, d_f) = (
                    num(v, "/bodies/0/position/2"),
                    num(v, "/bodies/1/position/2"),
                );
                let (vd_t, vd_f) = (
                    num(v, "/bodies/0/velocity/2"),
                    num(v, "/bodies/1/velocity/2"),
                );
                let ne = |b: usize| {
                    [
                        nan(num(v, &format!("/bodies/{b}/position/0"))),
                        nan(num(v, &format!("/bodies/{b}/position/1"))),
                    ]
                };
                Fr {
                    t: secs(m.log_ns),
                    z_r: nan(d_t - d_f + opts.z_r_offset_m),
                    dz_r: nan(vd_t - vd_f),
                    d_f: nan(d_f),
                    vd_f: nan(vd_f),
                    ne: [ne(0), ne(1)],
                }
            })
            .filter(|s| inside(s.t))
            .collect();
        let phases = runs(&setpoints, |s| s.t, |s| s.phase)
            .into_iter()
            .filter_map(|(a, b, p)| {
                phase_style(p).map(|(label, color)| Span {
                    t0: a,
                    t1: b,
                    label,
                    color,
                })
            })
            .collect();
        let holds = runs(&verdicts, |v| v.t, |v| v.state)
            .into_iter()
            .filter_map(|(a, b, s)| match SafetyState::try_from(s) {
                Ok(SafetyState::Hold) => Some(Span {
                    t0: a,
                    t1: b,
                    label: "safety hold",
                    color: RGBColor(220, 30, 30),
                }),
                Ok(SafetyState::Abort) => Some(Span {
                    t0: a,
                    t1: b,
                    label: "safety abort",
                    color: RGBColor(120, 0, 0),
                }),
                _ => None,
            })
            .collect();
        Self {
            setpoints,
            verdicts,
            frames,
            law,
            window,
            phases,
            holds,
            has_landing: start.is_some(),
        }
    }

    fn cone_panels(&self) -> Vec<Panel> {
        let v = &self.verdicts;
        vec![Panel {
            y_desc: "horizontal distance [m]",
            lines: vec![
                Line::solid("H_tf (eq. 27)", BLUE_L, v.iter().map(|x| (x.t, x.h_tf))),
                Line::dashed(
                    "H_b(z_r) = m z_r + q (eq. 28)",
                    RED_L,
                    v.iter().map(|x| (x.t, x.h_b)),
                ),
            ],
        }]
    }

    fn reference_panels(&self) -> Vec<Panel> {
        let s = &self.setpoints;
        vec![
            Panel {
                y_desc: "u = ddz_r^o [m/s²]",
                lines: vec![Line::solid("u", BLUE_L, s.iter().map(|x| (x.t, x.u)))],
            },
            Panel {
                y_desc: "dz_r^o [m/s]",
                lines: vec![Line::solid(
                    "dz_r^o",
                    BLUE_L,
                    s.iter().map(|x| (x.t, x.dz_r)),
                )],
            },
            Panel {
                y_desc: "z_r^o [m]",
                lines: vec![Line::solid("z_r^o", BLUE_L, s.iter().map(|x| (x.t, x.z_r)))],
            },
        ]
    }

    fn relative_panels(&self) -> Vec<Panel> {
        let (s, f) = (&self.setpoints, &self.frames);
        vec![
            Panel {
                y_desc: "dz_r [m/s]",
                lines: vec![
                    Line::solid(
                        "dz_r measured (vD_t - vD_f)",
                        BLUE_L,
                        f.iter().map(|x| (x.t, x.dz_r)),
                    ),
                    Line::dashed("dz_r^o set", RED_L, s.iter().map(|x| (x.t, x.dz_r))),
                ],
            },
            Panel {
                y_desc: "z_r [m]",
                lines: vec![
                    Line::solid(
                        "z_r measured (D_t - D_f)",
                        BLUE_L,
                        f.iter().map(|x| (x.t, x.z_r)),
                    ),
                    Line::dashed("z_r^o set", RED_L, s.iter().map(|x| (x.t, x.z_r))),
                ],
            },
        ]
    }

    fn absolute_panels(&self) -> Vec<Panel> {
        let (s, f) = (&self.setpoints, &self.frames);
        vec![
            Panel {
                y_desc: "vD_f [m/s] (NED, + down)",
                lines: vec![
                    Line::dashed(
                        "vD_f^o set (feed-forward)",
                        RED_L,
                        s.iter().map(|x| (x.t, x.vd_f)),
                    ),
                    Line::solid("vD_f measured", BLUE_L, f.iter().map(|x| (x.t, x.vd_f))),
                ],
            },
            Panel {
                y_desc: "D [m] (NED, + down)",
                lines: vec![
                    Line::dashed("D_f^o set (eq. 19)", RED_L, s.iter().map(|x| (x.t, x.d_f))),
                    Line::solid("D_f measured", BLUE_L, f.iter().map(|x| (x.t, x.d_f))),
                    Line::dashed(
                        "D_t^o set (eq. 22)",
                        GREEN_L,
                        s.iter().map(|x| (x.t, x.d_t)),
                    ),
                ],
            },
            Panel {
                y_desc: "aD_f^o [m/s²]",
                lines: vec![Line::dashed(
                    "aD_f^o set (feed-forward)",
                    RED_L,
                    s.iter().map(|x| (x.t, x.ad_f)),
                )],
            },
        ]
    }
}

// ---------------------------------------------------------------- drawing

const BLUE_L: RGBColor = RGBColor(20, 70, 200);
const RED_L: RGBColor = RGBColor(210, 40, 30);
const GREEN_L: RGBColor = RGBColor(30, 150, 60);

struct Line {
    label: String,
    color: RGBColor,
    dashed: bool,
    pts: Vec<(f64, f64)>,
}

impl Line {
    fn new(
        label: &str,
        color: RGBColor,
        dashed: bool,
        pts: impl Iterator<Item = (f64, f64)>,
    ) -> Self {
        Self {
            label: label.to_string(),
            color,
            dashed,
            pts: pts.filter(|p| p.0.is_finite()).collect(),
        }
    }
    fn solid(label: &str, color: RGBColor, pts: impl Iterator<Item = (f64, f64)>) -> Self {
        Self::new(label, color, false, pts)
    }
    fn dashed(label: &str, color: RGBColor, pts: impl Iterator<Item = (f64, f64)>) -> Self {
        Self::new(label, color, true, pts)
    }
    /// Runs of finite points (NaN, e.g. an untracked body, breaks the line).
    fn segments(&self) -> Vec<Vec<(f64, f64)>> {
        let mut out = vec![Vec::new()];
        for p in &self.pts {
            if p.1.is_finite() {
                if let Some(last) = out.last_mut() {
                    last.push(*p);
                }
            } else if out.last().is_some_and(|l| !l.is_empty()) {
                out.push(Vec::new());
            }
        }
        out.retain(|s| !s.is_empty());
        out
    }
}

struct Panel {
    y_desc: &'static str,
    lines: Vec<Line>,
}

fn y_range(panel: &Panel) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for l in &panel.lines {
        for p in &l.pts {
            if p.1.is_finite() {
                lo = lo.min(p.1);
                hi = hi.max(p.1);
            }
        }
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let span = (hi - lo).max(1e-3);
    // room at the bottom for the hold bars, at the top for the legend
    (lo - 0.12 * span, hi + 0.30 * span)
}

fn draw_figure(path: &Path, title: &str, panels: &[Panel], data: &Data) -> Result<(), String> {
    let height = figure_height(panels.len() as u32);
    let root = BitMapBackend::new(path, (WIDTH, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (top, body) = root.split_vertically(TITLE_HEIGHT);
    top.draw(&Text::new(
        title.to_string(),
        (20, 14),
        ("sans-serif", 22).into_font().style(FontStyle::Bold),
    ))
    .map_err(|e| e.to_string())?;
    let areas = body.split_evenly((panels.len(), 1));
    for (i, (area, panel)) in areas.iter().zip(panels).enumerate() {
        draw_panel(area, panel, data, i == 0).map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())?;
    Ok(())
}

/// Height of the ground track figure, pixels.
const TRACK_HEIGHT: u32 = 800;

/// The ground track (E across, N up, the same scale on both): the carrier and the follower
/// from mocap over the window, a circle at the landing's start and a cross at the touchdown.
/// False when there is nothing to draw.
fn draw_track(path: &Path, title: &str, data: &Data) -> Result<bool, String> {
    let pts = |b: usize| -> Vec<(f64, f64)> {
        data.frames
            .iter()
            .filter(|f| f.ne[b].iter().all(|v| v.is_finite()))
            .map(|f| (f.ne[b][1], f.ne[b][0]))
            .collect()
    };
    let (carrier, follower) = (pts(0), pts(1));
    if carrier.is_empty() && follower.is_empty() {
        return Ok(false);
    }
    let all = carrier.iter().chain(&follower);
    let (mut e0, mut e1, mut n0, mut n1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(e, n) in all {
        (e0, e1, n0, n1) = (e0.min(e), e1.max(e), n0.min(n), n1.max(n));
    }
    // the same metres per pixel on both axes, with a margin, at least 1 m across
    let plot_w = f64::from(WIDTH - 120);
    let plot_h = f64::from(TRACK_HEIGHT - TITLE_HEIGHT - 80);
    let span = ((e1 - e0) / plot_w)
        .max((n1 - n0) / plot_h)
        .max(1.0 / plot_h)
        * 1.1;
    let (ec, nc) = ((e0 + e1) / 2.0, (n0 + n1) / 2.0);
    let (ex, ny) = (span * plot_w / 2.0, span * plot_h / 2.0);
    let root = BitMapBackend::new(path, (WIDTH, TRACK_HEIGHT)).into_drawing_area();
    let draw = || -> DrawResult {
        root.fill(&WHITE)?;
        let (top, body) = root.split_vertically(TITLE_HEIGHT);
        top.draw(&Text::new(
            title.to_string(),
            (20, 14),
            ("sans-serif", 22).into_font().style(FontStyle::Bold),
        ))?;
        let mut chart = ChartBuilder::on(&body)
            .margin(12)
            .margin_right(24)
            .x_label_area_size(42)
            .y_label_area_size(70)
            .build_cartesian_2d((ec - ex)..(ec + ex), (nc - ny)..(nc + ny))?;
        chart
            .configure_mesh()
            .x_desc("E [m]")
            .y_desc("N [m]")
            .x_label_formatter(&|v| format!("{:.1}", if v.abs() < 0.05 { 0.0 } else { *v }))
            .y_label_formatter(&|v| format!("{:.1}", if v.abs() < 0.05 { 0.0 } else { *v }))
            .draw()?;
        for (pts, label, color) in [(&carrier, "carrier", BLUE), (&follower, "follower", RED)] {
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
        // the landing's start (t = 0) and the touchdown (the first setpoint in touchdown)
        let at = |t: f64| {
            data.frames
                .iter()
                .find(|f| f.t >= t && f.ne[1].iter().all(|v| v.is_finite()))
                .map(|f| (f.ne[1][1], f.ne[1][0]))
        };
        if let Some(p) = data.has_landing.then(|| at(0.0)).flatten() {
            chart
                .draw_series(std::iter::once(Circle::new(p, 6, BLACK.stroke_width(2))))?
                .label("landing starts")
                .legend(|(x, y)| Circle::new((x + 10, y), 5, BLACK.stroke_width(2)));
        }
        let touchdown = data
            .setpoints
            .iter()
            .find(|s| s.phase == Phase::Touchdown as u8)
            .and_then(|s| at(s.t));
        if let Some(p) = touchdown {
            chart
                .draw_series(std::iter::once(Cross::new(p, 8, BLACK.stroke_width(3))))?
                .label("touchdown")
                .legend(|(x, y)| Cross::new((x + 10, y), 5, BLACK.stroke_width(3)));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| e.to_string())?;
    Ok(true)
}

type DrawResult =
    Result<(), DrawingAreaErrorKind<<BitMapBackend<'static> as DrawingBackend>::ErrorType>>;

/// Draws one panel; the phase and hold entries of the legend only on the first (`marks_legend`).
fn draw_panel(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    panel: &Panel,
    data: &Data,
    marks_legend: bool,
) -> DrawResult {
    let (x0, x1) = if data.window.1 > data.window.0 {
        data.window
    } else {
        (data.window.0 - 1.0, data.window.0 + 1.0)
    };
    let (y0, y1) = y_range(panel);
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .margin_right(24)
        .x_label_area_size(42)
        .y_label_area_size(80)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    let decimals = |span: f64| match span {
        s if s >= 20.0 => 0,
        s if s >= 2.0 => 1,
        s if s >= 0.2 => 2,
        _ => 3,
    };
    let (dx, dy) = (decimals(x1 - x0), decimals(y1 - y0));
    // no "-0.0" labels
    let fmt = |v: f64, d: usize| format!("{:.*}", d, if v.abs() < 1e-9 { 0.0 } else { v });
    let xf = move |v: &f64| fmt(*v, dx);
    let yf = move |v: &f64| fmt(*v, dy);
    chart
        .configure_mesh()
        .x_label_formatter(&xf)
        .y_label_formatter(&yf)
        .x_desc(if data.has_landing {
            "t [s] (0: landing start)"
        } else {
            "t [s] (0: first message; no landing in the recording)"
        })
        .y_desc(panel.y_desc)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(205, 205, 205))
        .draw()?;
    // phases: shaded bands, one legend entry per phase present
    let mut seen: Vec<&str> = Vec::new();
    for s in &data.phases {
        let color = s.color;
        let series = chart.draw_series(std::iter::once(Rectangle::new(
            [(s.t0, y0), (s.t1, y1)],
            color.mix(0.13).filled(),
        )))?;
        if marks_legend && !seen.contains(&s.label) {
            seen.push(s.label);
            series.label(s.label).legend(move |(x, y)| {
                Rectangle::new([(x, y - 6), (x + 20, y + 6)], color.mix(0.35).filled())
            });
        }
    }
    // safety holds: bars along the bottom
    let bar = (y1 - y0) * 0.06;
    for s in &data.holds {
        let color = s.color;
        let series = chart.draw_series(std::iter::once(Rectangle::new(
            [(s.t0, y0), (s.t1, y0 + bar)],
            color.mix(0.8).filled(),
        )))?;
        if marks_legend && !seen.contains(&s.label) {
            seen.push(s.label);
            series.label(s.label).legend(move |(x, y)| {
                Rectangle::new([(x, y - 4), (x + 20, y + 4)], color.mix(0.8).filled())
            });
        }
    }
    for l in &panel.lines {
        let style = l.color.stroke_width(2);
        let mut labelled = false;
        for seg in l.segments() {
            let anno = if l.dashed {
                chart.draw_series(DashedLineSeries::new(seg, 10, 6, style))?
            } else {
                // two-point paths: no joins, so no miter spikes at the sharp corners of noisy
                // measurements (plotters draws wide polylines with miter joins)
                if seg.len() == 1 {
                    chart.draw_series(std::iter::once(Circle::new(seg[0], 1, style.filled())))?
                } else {
                    chart.draw_series(
                        seg.windows(2)
                            .map(|w| PathElement::new(vec![w[0], w[1]], style)),
                    )?
                }
            };
            if !labelled {
                labelled = true;
                let dashed = l.dashed;
                anno.label(l.label.clone()).legend(move |(x, y)| {
                    if dashed {
                        PathElement::new(vec![(x, y), (x + 8, y)], style)
                    } else {
                        PathElement::new(vec![(x, y), (x + 20, y)], style)
                    }
                });
            }
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font(("sans-serif", 14))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(120, 120, 120))
        .draw()?;
    Ok(())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn runs_merge_equal_neighbours_and_end_at_the_next_start() {
        let v = [(0.0, 1u8), (1.0, 1), (2.0, 3), (3.0, 3), (4.0, 1)];
        let r = runs(&v, |x| x.0, |x| x.1);
        assert_eq!(r, vec![(0.0, 2.0, 1), (2.0, 4.0, 3), (4.0, 4.0, 1)]);
    }

    #[test]
    fn nan_breaks_a_line() {
        let l = Line::solid(
            "x",
            BLUE_L,
            [(0.0, 1.0), (1.0, f64::NAN), (2.0, 2.0), (3.0, 3.0)].into_iter(),
        );
        assert_eq!(
            l.segments(),
            vec![vec![(0.0, 1.0)], vec![(2.0, 2.0), (3.0, 3.0)]]
        );
    }
}
