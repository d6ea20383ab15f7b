//! `explorer-agent report`: the paper's Fig. 11–12 (MAR and BHA against training episode,
//! smoothed over windows of v_e = episodes/250, trained against random) as PNG, and the
//! Table-4-style summary as Markdown, from the files `train` and `eval` wrote.

use anyhow::{bail, Context, Result};
use explorer_model::{curve_window, windowed_means};
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};
use std::sync::Once;

use crate::checkpoint::write_text_atomic;
use crate::eval::EvalSummary;
use crate::metrics::{read_jsonl, EpisodeRecord};
use crate::selection::{ValidationRecord, BEST};
use crate::train::{RunInfo, TrainSummary};

/// Validated settings of a report.
#[derive(Debug, Clone)]
pub struct ReportSettings {
    /// Training run directories (run.json, episodes.jsonl, summary.json).
    pub runs: Vec<PathBuf>,
    /// Evaluation summaries (`<name>.json` written by `eval`).
    pub evals: Vec<PathBuf>,
    /// Where the PNGs and `table4.md` go.
    pub out_dir: PathBuf,
}

/// The paper's Table 4: (level, WR random, WR trained, PMC random, PMC trained, hours).
pub const PAPER_TABLE_4: [(&str, f64, f64, f64, f64, f64); 4] = [
    ("D0", 2.22, 71.45, 56.54, 90.29, 2.0),
    ("D1", 2.13, 83.49, 56.96, 93.62, 4.2),
    ("D2", 1.94, 59.78, 56.27, 89.63, 11.5),
    ("D3", 1.76, 6.86, 51.48, 58.48, 22.3),
];

/// A training run as the report sees it.
#[derive(Debug)]
struct Run {
    name: String,
    info: RunInfo,
    episodes: Vec<EpisodeRecord>,
    summary: Option<TrainSummary>,
    selection: Option<ValidationRecord>,
}

fn load_run(dir: &Path) -> Result<Run> {
    let info: RunInfo = serde_json::from_str(
        &fs::read_to_string(dir.join("run.json"))
            .with_context(|| format!("read {}/run.json", dir.display()))?,
    )?;
    let episodes = read_jsonl(&dir.join("episodes.jsonl"))?;
    let summary = fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let selection = fs::read_to_string(dir.join(BEST).join("selection.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let name = dir.file_name().map_or_else(
        || dir.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    Ok(Run {
        name,
        info,
        episodes,
        summary,
        selection,
    })
}

fn fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // plotters' ab_glyph backend draws only fonts registered by name; the DejaVu bytes are
        // compiled in, so no system font or fontconfig is involved.
        let _ = register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

/// The training runs and evaluations of one level.
type LevelInputs<'a> = (Vec<&'a Run>, Vec<(PathBuf, &'a EvalSummary)>);

/// One smoothed curve: (label, points (episode, value)).
type Curve = (String, Vec<(f64, f64)>);

/// A curve's points (episode, mean) over the windows of [`windowed_means`] (which leaves out a
/// last window shorter than half of one), each drawn at its window's last episode.
fn smoothed(values: &[f64], window: usize) -> Vec<(f64, f64)> {
    let window = window.max(1);
    windowed_means(values, window)
        .into_iter()
        .enumerate()
        .map(|(i, v)| (((i + 1) * window).min(values.len()) as f64, v))
        .filter(|(_, v)| v.is_finite())
        .collect()
}

/// Draws `curves` into a PNG at `path`.
pub fn plot(path: &Path, title: &str, y_label: &str, curves: &[Curve]) -> Result<()> {
    fonts();
    let points: Vec<&(f64, f64)> = curves.iter().flat_map(|c| &c.1).collect();
    if points.is_empty() {
        bail!("nothing to plot for {title}");
    }
    let x_max = points.iter().map(|p| p.0).fold(1.0, f64::max);
    let (mut lo, mut hi) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.1), b.max(p.1))
        });
    if hi - lo < 1e-9 {
        lo -= 0.5;
        hi += 0.5;
    }
    let pad = 0.05 * (hi - lo);
    const SIZE: (u32, u32) = (900, 560);
    let mut rgb = vec![0u8; 3 * (SIZE.0 * SIZE.1) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(42)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..x_max, (lo - pad)..(hi + pad))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        chart
            .configure_mesh()
            .x_desc("episode")
            .y_desc(y_label)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let colours = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
        for (i, (label, pts)) in curves.iter().enumerate() {
            let colour = colours[i % colours.len()];
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
                .map_err(|e| anyhow::anyhow!("{e}"))?
                .label(label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    crate::png_file::write_rgb(path, &rgb, SIZE.0, SIZE.1)
}

fn fmt(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "–".into()
    }
}

/// Writes the figures and `table4.md`; returns the files written.
pub fn report(s: &ReportSettings) -> Result<Vec<PathBuf>> {
    fs::create_dir_all(&s.out_dir)?;
    let runs: Vec<Run> = s.runs.iter().map(|d| load_run(d)).collect::<Result<_>>()?;
    let evals: Vec<(PathBuf, EvalSummary)> = s
        .evals
        .iter()
        .map(|p| {
            let t = fs::read_to_string(p).with_context(|| format!("read {}", p.display()))?;
            Ok((
                p.clone(),
                serde_json::from_str(&t).with_context(|| format!("parse {}", p.display()))?,
            ))
        })
        .collect::<Result<_>>()?;
    let mut written = Vec::new();

    // Curves per level: each training run, and the random baseline's evaluation episodes.
    let mut levels: BTreeMap<String, LevelInputs<'_>> = BTreeMap::new();
    for r in &runs {
        levels.entry(r.info.level.clone()).or_default().0.push(r);
    }
    for (p, e) in &evals {
        levels
            .entry(e.level.clone())
            .or_default()
            .1
            .push((p.clone(), e));
    }
    for (level, (level_runs, level_evals)) in &levels {
        if level_runs.is_empty() {
            continue;
        }
        let longest = level_runs
            .iter()
            .map(|r| r.episodes.len())
            .max()
            .unwrap_or(1);
        let window = curve_window(longest);
        let mut mar: Vec<Curve> = Vec::new();
        let mut bha: Vec<Curve> = Vec::new();
        for r in level_runs {
            let m: Vec<f64> = r.episodes.iter().map(|e| e.mar).collect();
            let b: Vec<f64> = r
                .episodes
                .iter()
                .map(|e| e.bha.unwrap_or(f64::NAN))
                .collect();
            mar.push((format!("trained: {}", r.name), smoothed(&m, window)));
            bha.push((format!("trained: {}", r.name), smoothed(&b, window)));
        }
        for (p, e) in level_evals.iter().filter(|(_, e)| e.policy == "random") {
            let file = p.with_file_name(format!(
                "{}.episodes.jsonl",
                p.file_stem()
                    .map_or_else(String::new, |s| s.to_string_lossy().into_owned())
            ));
            if let Ok(eps) = read_jsonl::<EpisodeRecord>(&file) {
                let eps = &eps[..eps.len().min(longest)];
                let m: Vec<f64> = eps.iter().map(|x| x.mar).collect();
                let b: Vec<f64> = eps.iter().map(|x| x.bha.unwrap_or(f64::NAN)).collect();
                mar.push((
                    format!("random ({} episodes)", e.episodes),
                    smoothed(&m, window),
                ));
                bha.push((
                    format!("random ({} episodes)", e.episodes),
                    smoothed(&b, window),
                ));
            }
        }
        let mar_path = s.out_dir.join(format!("mar_{}.png", level.to_lowercase()));
        plot(
            &mar_path,
            &format!("{level}: MAR (Eq. 24), v_e = {window} episodes"),
            "MAR",
            &mar,
        )?;
        let bha_path = s.out_dir.join(format!("bha_{}.png", level.to_lowercase()));
        plot(
            &bha_path,
            &format!("{level}: behaviour angle q/π, v_e = {window} episodes"),
            "BHA (q/π)",
            &bha,
        )?;
        written.push(mar_path);
        written.push(bha_path);
    }

    let table = table_markdown(&runs, &evals);
    let table_path = s.out_dir.join("table4.md");
    write_text_atomic(&table_path, &table)?;
    written.push(table_path);
    Ok(written)
}

fn table_markdown(runs: &[Run], evals: &[(PathBuf, EvalSummary)]) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Results in the style of the paper's Table 4\n");
    let _ = writeln!(
        md,
        "Evaluation: fixed seeds 2^63 + i that training never uses, the same list for every \
         policy. WR and PMC in %, MAR of Eq. 24, BHA = mean q/π (< 0.5 approaches).\n"
    );
    let _ = writeln!(
        md,
        "| level | policy | episodes | WR % (95 % CI) | PMC % (95 % CI) | MAR (95 % CI) | BHA (95 % CI) | mean length | eval time s |"
    );
    let _ = writeln!(
        md,
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    let mut sorted: Vec<&(PathBuf, EvalSummary)> = evals.iter().collect();
    sorted.sort_by(|a, b| {
        (a.1.level.as_str(), a.0.as_path()).cmp(&(b.1.level.as_str(), b.0.as_path()))
    });
    for (p, e) in sorted {
        let name = match &e.agent {
            Some(a) => format!(
                "trained `{}` ({a}, {})",
                p.file_stem()
                    .map_or_else(String::new, |s| s.to_string_lossy().into_owned()),
                if e.noise > 0.0 {
                    format!("σ = {}", e.noise)
                } else {
                    "deterministic".into()
                }
            ),
            None => e.policy.clone(),
        };
        let ci = |v: f64, range: Option<[f64; 2]>, digits: usize| match range {
            Some([lo, hi]) if lo.is_finite() && hi.is_finite() => format!(
                "{} ({}–{})",
                fmt(v, digits),
                fmt(lo, digits),
                fmt(hi, digits)
            ),
            _ => fmt(v, digits),
        };
        let iv = e.intervals;
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            e.level,
            name,
            e.episodes,
            ci(e.wr, iv.map(|i| i.wr), 2),
            ci(e.pmc, iv.map(|i| i.pmc), 2),
            ci(e.mar, iv.map(|i| i.mar), 3),
            ci(e.bha, iv.map(|i| i.bha), 3),
            fmt(e.mean_length, 1),
            fmt(e.seconds, 1)
        );
    }
    if !runs.is_empty() {
        let _ = writeln!(md, "\n## Training runs\n");
        let _ = writeln!(
            md,
            "| run | level | preset | belief | episodes | transitions (decisions) | wall-clock min | transitions/s | updates/s | ELBO updates/s | WR % over training | PMC % over training | WR % last 1000 | selected on validation | machine |"
        );
        let _ = writeln!(
            md,
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
        );
        for r in runs {
            let n = r.episodes.len().max(1) as f64;
            let wr = 100.0 * r.episodes.iter().filter(|e| e.won()).count() as f64 / n;
            let pmc = 100.0 * r.episodes.iter().filter(|e| e.located).count() as f64 / n;
            let c = &r.info.config;
            let belief = if c.belief {
                format!("on ({})", c.belief_inputs)
            } else {
                "off".into()
            };
            let (steps, mins, sps, ups, bps) = r.summary.as_ref().map_or(
                (f64::NAN, f64::NAN, f64::NAN, f64::NAN, f64::NAN),
                |s| {
                    (
                        s.progress.env_steps as f64,
                        s.progress.train_seconds / 60.0,
                        s.env_steps_per_s,
                        s.updates_per_s,
                        s.belief_updates_per_s,
                    )
                },
            );
            let last = &r.episodes[r.episodes.len().saturating_sub(1000)..];
            let wr_last =
                100.0 * last.iter().filter(|e| e.won()).count() as f64 / last.len().max(1) as f64;
            let selected = r.selection.as_ref().map_or_else(
                || "none (last checkpoint)".to_owned(),
                |v| {
                    let modes: Vec<String> = v
                        .modes
                        .iter()
                        .map(|m| format!("σ {} WR {:.1}", m.noise, m.wr))
                        .collect();
                    let round = v
                        .finalists
                        .map_or_else(String::new, |n| format!(" (final round of {n})"));
                    format!(
                        "at {} steps, {} episodes{round}: {}",
                        v.env_steps,
                        v.episodes,
                        modes.join(" / ")
                    )
                },
            );
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                r.name,
                r.info.level,
                c.preset,
                belief,
                r.episodes.len(),
                fmt(steps, 0),
                fmt(mins, 1),
                fmt(sps, 0),
                fmt(ups, 1),
                fmt(bps, 2),
                fmt(wr, 2),
                fmt(pmc, 2),
                fmt(wr_last, 2),
                selected,
                r.info.machine
            );
        }
    }
    let _ = writeln!(
        md,
        "\n## The paper's Table 4 (10 000 training episodes per level)\n"
    );
    let _ = writeln!(
        md,
        "| level | WR random % | WR trained % | PMC random % | PMC trained % | training h |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- |");
    for (l, wr_r, wr_t, pmc_r, pmc_t, h) in PAPER_TABLE_4 {
        let _ = writeln!(md, "| {l} | {wr_r} | {wr_t} | {pmc_r} | {pmc_t} | {h} |");
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_last_window_is_left_out_and_a_longer_one_drawn_at_its_end() {
        let ones = |n: usize| vec![1.0; n];
        // 9 values in windows of 4: the last holds 1 value (< 2) and is left out.
        let mut v = ones(8);
        v.push(-5.0);
        assert_eq!(smoothed(&v, 4), vec![(4.0, 1.0), (8.0, 1.0)]);
        // 10 values: the last window holds 2 (half of 4) and is drawn at episode 10.
        v.push(-3.0);
        assert_eq!(smoothed(&v, 4), vec![(4.0, 1.0), (8.0, 1.0), (10.0, -4.0)]);
        // Fewer values than one window: the one partial window is the curve.
        assert_eq!(smoothed(&ones(3), 4), vec![(3.0, 1.0)]);
    }

    #[test]
    fn plots_a_png_without_system_fonts() {
        let dir = std::env::temp_dir().join(format!("explorer-agent-plot-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.png");
        let curve: Vec<(f64, f64)> = (0..50)
            .map(|i| (i as f64, (i as f64 / 5.0).sin()))
            .collect();
        plot(&p, "test", "y", &[("a".into(), curve)]).unwrap();
        let bytes = fs::read(&p).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(bytes.len() > 5_000, "a real picture, {} bytes", bytes.len());
        if let Some(keep) = std::env::var_os("EXPLORER_PLOT_SHOT") {
            fs::copy(&p, keep).unwrap();
        }
        fs::remove_dir_all(&dir).unwrap();
    }
}
