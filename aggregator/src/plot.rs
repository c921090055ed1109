//! The score as a figure: the thesis's Fig. 5.9.
//!
//! Each scored (time, vehicle) of a [`Score`] is one point: X is where the
//! truth vehicle was along the bridge then (m, mean of its tires; the deck
//! is 0–122 m), Y its per-frame maximum tire error (cm). One colour per
//! truth vehicle; a dashed line at the score's p95 and a red one at the
//! thesis's 33 cm maximum, so that a run reads at a glance against the
//! published result. The caption gives the run's name and p50 / p95 / max.
//!
//! Drawn by `plotters` into an RGB buffer, encoded by `png`, written to a
//! temporary file beside the target and renamed onto it, so that a reader
//! never sees half a PNG. Text goes through `ab_glyph` from a TrueType file
//! read at run time ([`find_font`]): no fontconfig or freetype.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use anyhow::{anyhow, bail, Context, Result};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::score::Score;

/// Size of the figure (px).
pub const SIZE: (u32, u32) = (1280, 720);
/// The thesis's maximum per-frame tire error (cm), drawn as a reference.
pub const THESIS_MAX_CM: f64 = 33.0;
/// The deck's extent along X (m).
pub const DECK_X: (f64, f64) = (0.0, 122.0);
/// The environment variable naming a TTF to use instead of [`FONT_PATHS`].
pub const FONT_ENV: &str = "DECKWATCH_FONT";
/// Where a sans-serif TTF usually lies on Debian and Ubuntu, first found
/// wins: DejaVu Sans (`fonts-dejavu-core`, which `deploy/install-deps.sh`
/// installs), then Liberation Sans (`fonts-liberation2`,
/// `fonts-liberation`) and FreeSans (`fonts-freefont-ttf`).
pub const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation2/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/freefont/FreeSans.ttf",
];

/// Vehicle colours (Tableau 10 without its grey and its red, which is the
/// thesis line's); cycled past eight vehicles.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
const THESIS_COLOUR: RGBColor = RGBColor(214, 39, 40);
/// Vehicles named in the legend; past that one "+ N more" line.
const LEGEND_VEHICLES: usize = 12;
const FONT: &str = "sans-serif";

/// The font file to use: `override_path` (the value of [`FONT_ENV`]) when
/// given, which must exist; else the first of `candidates` that exists.
/// Pure but for looking at the file system, so that tests need not set
/// environment variables.
pub fn find_font<P: AsRef<Path>>(
    override_path: Option<&Path>,
    candidates: &[P],
) -> Result<PathBuf> {
    if let Some(p) = override_path {
        if p.is_file() {
            return Ok(p.to_path_buf());
        }
        bail!("{FONT_ENV}={}: no such font file", p.display());
    }
    if let Some(p) = candidates.iter().map(AsRef::as_ref).find(|p| p.is_file()) {
        return Ok(p.to_path_buf());
    }
    let tried: Vec<String> = candidates
        .iter()
        .map(|p| p.as_ref().display().to_string())
        .collect();
    bail!(
        "no font for the plot: tried {}; install the Debian package fonts-dejavu-core \
         or set {FONT_ENV} to a .ttf file",
        tried.join(", ")
    )
}

/// Registers `path` as plotters' sans-serif font, once per distinct path
/// (plotters wants `'static` bytes: each distinct font is leaked once).
fn register_font(path: &Path) -> Result<()> {
    static REGISTERED: Mutex<Option<PathBuf>> = Mutex::new(None);
    let mut done = REGISTERED
        .lock()
        .map_err(|_| anyhow!("font registry poisoned"))?;
    if done.as_deref() == Some(path) {
        return Ok(());
    }
    let bytes = std::fs::read(path).with_context(|| format!("reading font {}", path.display()))?;
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    plotters::style::register_font(FONT, FontStyle::Normal, bytes)
        .map_err(|_| anyhow!("{}: not a TrueType/OpenType font", path.display()))?;
    *done = Some(path.to_path_buf());
    Ok(())
}

/// The run's name for a title: the name of the directory holding the
/// truth file (`runs/r17/truth.csv` → `r17`), else the file's own name.
pub fn run_name(truth: &Path) -> String {
    let abs = std::fs::canonicalize(truth).unwrap_or_else(|_| truth.to_path_buf());
    // `<run>/render/truth.csv` (deckwatch-sim's layout under a run) is `<run>`.
    let dir = abs.parent().map(|d| match d.file_name() {
        Some(n) if n == "render" => d.parent().unwrap_or(d),
        _ => d,
    });
    dir.and_then(Path::file_name)
        .or_else(|| abs.file_name())
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| truth.display().to_string())
}

/// Draws Fig. 5.9 of `score` to the PNG `path` (see the module doc), with
/// `title` and the score's p50 / p95 / max as its caption. The font is
/// [`FONT_ENV`]'s, else the first of [`FONT_PATHS`].
pub fn plot_score(score: &Score, title: &str, path: &Path) -> Result<()> {
    let over = std::env::var_os(FONT_ENV)
        .filter(|v| !v.is_empty())
        .map(PathBuf::from);
    register_font(&find_font(over.as_deref(), FONT_PATHS)?)?;
    let (w, h) = SIZE;
    let mut rgb = vec![0u8; w as usize * h as usize * 3];
    draw(score, title, &mut rgb).context("drawing the score plot")?;
    write_png(&rgb, path)
}

/// Points (X m, error cm) per truth vehicle; non-finite ones left out.
fn series(score: &Score) -> BTreeMap<u32, Vec<(f64, f64)>> {
    let mut by: BTreeMap<u32, Vec<(f64, f64)>> = BTreeMap::new();
    for f in &score.frames {
        let p = (f.vehicle_x, f.max_error_m * 100.0);
        if p.0.is_finite() && p.1.is_finite() {
            by.entry(f.truth_vehicle).or_default().push(p);
        }
    }
    by
}

fn draw(score: &Score, title: &str, rgb: &mut [u8]) -> Result<()> {
    let by = series(score);
    let pts = || by.values().flatten();
    let x_lo = pts().map(|p| p.0).fold(DECK_X.0, f64::min);
    let x_hi = pts().map(|p| p.0).fold(DECK_X.1, f64::max);
    let y_hi = pts().map(|p| p.1 * 1.1).fold(THESIS_MAX_CM + 2.0, f64::max);
    let caption = if by.is_empty() {
        format!("{title} — no scored frames")
    } else {
        format!(
            "{title} — p50 {:.1} cm, p95 {:.1} cm, max {:.1} cm ({} frames)",
            score.p50_m * 100.0,
            score.p95_m * 100.0,
            score.max_m * 100.0,
            score.frames.len()
        )
    };

    let root = BitMapBackend::with_buffer(rgb, SIZE).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(caption, (FONT, 26))
        .margin(20)
        .x_label_area_size(60)
        .y_label_area_size(80)
        .build_cartesian_2d(x_lo..x_hi, 0.0..y_hi)?;
    chart
        .configure_mesh()
        .x_desc("vehicle X along the bridge (m)")
        .y_desc("per-frame max tire error (cm)")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .label_style((FONT, 18))
        .axis_desc_style((FONT, 20))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;

    for (i, (id, p)) in by.iter().enumerate() {
        let c = PALETTE[i % PALETTE.len()];
        let s = chart.draw_series(p.iter().map(|&xy| Circle::new(xy, 3, c.filled())))?;
        if i < LEGEND_VEHICLES {
            s.label(format!("vehicle {id}"))
                .legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
        }
    }
    if by.len() > LEGEND_VEHICLES {
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
            .label(format!("+ {} more vehicles", by.len() - LEGEND_VEHICLES))
            .legend(|(x, y)| EmptyElement::at((x, y)));
    }

    let thesis = THESIS_COLOUR.stroke_width(2);
    chart
        .draw_series(LineSeries::new(
            [(x_lo, THESIS_MAX_CM), (x_hi, THESIS_MAX_CM)],
            thesis,
        ))?
        .label(format!("thesis maximum {THESIS_MAX_CM:.0} cm"))
        .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], thesis));
    chart.draw_series(std::iter::once(Text::new(
        format!("thesis maximum {THESIS_MAX_CM:.0} cm"),
        (x_lo + 0.01 * (x_hi - x_lo), THESIS_MAX_CM),
        TextStyle::from((FONT, 18).into_font())
            .color(&THESIS_COLOUR)
            .pos(Pos::new(HPos::Left, VPos::Bottom)),
    )))?;

    if by.is_empty() {
        chart.draw_series(std::iter::once(Text::new(
            "no scored frames",
            ((x_lo + x_hi) / 2.0, y_hi / 2.0),
            TextStyle::from((FONT, 36).into_font()).pos(Pos::new(HPos::Center, VPos::Center)),
        )))?;
    } else {
        let p95 = score.p95_m * 100.0;
        let dashed = BLACK.stroke_width(2);
        chart
            .draw_series(DashedLineSeries::new(
                [(x_lo, p95), (x_hi, p95)],
                10,
                6,
                dashed,
            ))?
            .label(format!("p95 {p95:.1} cm"))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], dashed));
    }

    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, 16))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// Encodes `rgb` (of [`SIZE`]) as PNG to a temporary file beside `path`,
/// then renames it onto `path`.
fn write_png(rgb: &[u8], path: &Path) -> Result<()> {
    let name = path
        .file_name()
        .with_context(|| format!("{}: not a file name", path.display()))?;
    let tmp = path.with_file_name(format!(
        ".{}.{}.tmp",
        name.to_string_lossy(),
        std::process::id()
    ));
    let write = || -> Result<()> {
        let file = std::fs::File::create(&tmp)?;
        let mut enc = png::Encoder::new(BufWriter::new(file), SIZE.0, SIZE.1);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header()?;
        w.write_image_data(rgb)?;
        w.finish()?;
        Ok(())
    };
    if let Err(e) = write().and_then(|()| Ok(std::fs::rename(&tmp, path)?)) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e.context(format!("writing {}", path.display())));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::score::FrameError;
    use std::collections::BTreeSet;

    fn score(frames: Vec<FrameError>) -> Score {
        let mut e: Vec<f64> = frames.iter().map(|f| f.max_error_m).collect();
        e.sort_by(f64::total_cmp);
        let q = |q: f64| e.get(((e.len().max(1) - 1) as f64 * q) as usize).copied();
        Score {
            truth_vehicles: 2,
            output_vehicles: 2,
            unmatched_output_vehicles: 0,
            scored_frames: frames.len(),
            p50_m: q(0.5).unwrap_or(0.0),
            p95_m: q(0.95).unwrap_or(0.0),
            max_m: e.last().copied().unwrap_or(0.0),
            rms_m: 0.0,
            in_ellipse_90: 0.9,
            coverage: 1.0,
            covered_truth_frames: frames.len(),
            identity_switches: 0,
            frames,
        }
    }

    /// Two vehicles crossing the deck, errors growing towards the ends.
    fn two_vehicles() -> Score {
        let mut frames = Vec::new();
        for v in [1u32, 2] {
            for k in 0..200 {
                let x = 0.6 * k as f64 + 2.0 * v as f64;
                frames.push(FrameError {
                    time_ns: k * 33_333_333,
                    truth_vehicle: v,
                    output_vehicle: 10 + u64::from(v),
                    vehicle_x: x,
                    max_error_m: 0.03 + 0.002 * (x - 61.0).abs() + 0.01 * f64::from(v),
                    tires: 6,
                });
            }
        }
        score(frames)
    }

    fn decode(path: &Path) -> (u32, u32, Vec<[u8; 3]>) {
        let dec = png::Decoder::new(std::fs::File::open(path).unwrap());
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!(info.color_type, png::ColorType::Rgb);
        let px = buf[..info.buffer_size()]
            .chunks_exact(3)
            .map(|c| [c[0], c[1], c[2]])
            .collect();
        (info.width, info.height, px)
    }

    fn is_grey(p: &[u8; 3]) -> bool {
        let (lo, hi) = (p.iter().min().unwrap(), p.iter().max().unwrap());
        hi - lo < 30
    }

    #[test]
    fn two_vehicles_plot_in_their_own_colours() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("fig.png");
        plot_score(&two_vehicles(), "synthetic", &path).unwrap();
        let (w, h, px) = decode(&path);
        assert_eq!((w, h), SIZE);
        let non_white = px.iter().filter(|p| **p != [255; 3]).count();
        assert!(non_white > 5_000, "{non_white} non-white pixels");
        let colours: BTreeSet<[u8; 3]> = px.iter().filter(|p| !is_grey(p)).copied().collect();
        assert!(colours.len() >= 2, "{colours:?}");
        for c in &PALETTE[..2] {
            assert!(colours.contains(&[c.0, c.1, c.2]), "no pixel of {c:?}");
        }
        // Only the figure is left in the directory: the temporary file is gone.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn an_empty_score_still_plots() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("empty.png");
        plot_score(&score(Vec::new()), "empty", &path).unwrap();
        let (w, h, px) = decode(&path);
        assert_eq!((w, h), SIZE);
        assert!(px.iter().filter(|p| **p != [255; 3]).count() > 1_000);
    }

    #[test]
    fn a_missing_override_font_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("nope.ttf");
        let e = find_font(Some(&missing), FONT_PATHS)
            .unwrap_err()
            .to_string();
        assert!(e.contains(&missing.display().to_string()), "{e}");
        assert!(e.contains(FONT_ENV), "{e}");
    }

    #[test]
    fn the_first_existing_candidate_is_used_and_none_names_them_all() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a.ttf"), dir.path().join("b.ttf"));
        std::fs::write(&b, b"").unwrap();
        assert_eq!(find_font(None, &[&a, &b]).unwrap(), b);
        let e = find_font(None, &[&a]).unwrap_err().to_string();
        assert!(e.contains(&a.display().to_string()), "{e}");
        assert!(e.contains("fonts-dejavu-core"), "{e}");
    }

    #[test]
    fn the_run_is_named_by_the_truth_files_directory() {
        assert_eq!(run_name(Path::new("/no/such/runs/r17/truth.csv")), "r17");
        assert_eq!(run_name(Path::new("/no/such/t07/render/truth.csv")), "t07");
    }
}
