//! `archive.json` and `archive.svg`: MAP-Elites' grid ([`gprl_engine::search::map_elites`]) as data and as a
//! heatmap of the best mean return per cell with the chosen policy marked.
//!
//! `archive.json` is written with every checkpoint and once more at the end (then with `chosen` set); others
//! read it while the run goes on (it is replaced atomically). Its shape, format 1:
//!
//! ```text
//! {"format":1,"generation":G,
//!  "features":[{"name":"hip_1_angle","index":4,"low":0.0,"high":2.5,"bins":10},{…}],
//!  "cells":[{"cell":[i,j],"members":[{"id":N,"mean":m,"episodes":k,"complexity":c,"formula":"…"}]}],
//!  "chosen":ID_or_null}
//! ```
//!
//! `cells` lists the non-empty cells in (i, j) order, `i` on the first feature; `members` are best first (mean
//! return descending, then id); `episodes` counts the policy's training returns; `formula` is its simplified
//! readable form. `chosen` is the returned policy's id once the run has finished (`null` before); during the
//! NSGA-II pass the archive is the one the grid phase left, and the chosen policy, which comes from the pass,
//! is one of its members only if it was kept in a cell.

use plotters::prelude::*;
use serde::Serialize;

use gprl_engine::genome::{Genome, Shape};
use gprl_engine::search::grid::{Archive, Cell, Feature, Grid};

/// The format version of `archive.json`.
pub(crate) const ARCHIVE_FORMAT: u32 = 1;

/// `archive.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub(crate) struct ArchiveFile {
    /// [`ARCHIVE_FORMAT`].
    pub format: u32,
    /// The last completed generation.
    pub generation: u32,
    /// The grid's two axes.
    pub features: Vec<FeatureEntry>,
    /// The non-empty cells.
    pub cells: Vec<CellEntry>,
    /// The returned policy, once chosen.
    pub chosen: Option<u64>,
}

/// One axis of the grid.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub(crate) struct FeatureEntry {
    /// The observation's name.
    pub name: String,
    /// Its index.
    pub index: u32,
    /// The range's lower end.
    pub low: f64,
    /// Its upper end.
    pub high: f64,
    /// Intervals.
    pub bins: u32,
}

/// One non-empty cell.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub(crate) struct CellEntry {
    /// Its interval on each feature.
    pub cell: Cell,
    /// Its policies, best first.
    pub members: Vec<MemberEntry>,
}

/// One policy of a cell.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub(crate) struct MemberEntry {
    /// Policy id.
    pub id: u64,
    /// Mean training return.
    pub mean: f64,
    /// Training returns it has.
    pub episodes: u64,
    /// Complexity.
    pub complexity: u32,
    /// Simplified readable form.
    pub formula: String,
}

/// The name of observation `index` in `names` (`obs[i]` past their end).
fn obs_name(names: &[String], index: u32) -> String {
    names
        .get(index as usize)
        .cloned()
        .unwrap_or_else(|| format!("obs[{index}]"))
}

/// `archive.json` of `archive` (formulas from `readable`, which may fail for a policy: its message then stands
/// in for the formula).
pub(crate) fn archive_file<G: Genome>(
    archive: &Archive<G>,
    features: &[Feature],
    env: &gprl_core::envs::EnvSpec,
    shape: &Shape,
    generation: u32,
    chosen: Option<u64>,
) -> ArchiveFile {
    let features = features
        .iter()
        .map(|f| FeatureEntry {
            name: obs_name(&env.obs_names, f.index),
            index: f.index,
            low: f.low,
            high: f.high,
            bins: f.bins,
        })
        .collect();
    let cells = archive
        .cells
        .iter()
        .map(|(&cell, list)| CellEntry {
            cell,
            members: list
                .iter()
                .map(|&i| {
                    let m = &archive.members[i];
                    MemberEntry {
                        id: m.id,
                        mean: m.stats.mean,
                        episodes: m.stats.n,
                        complexity: m.complexity,
                        formula: m
                            .genome
                            .readable(env, shape)
                            .map_or_else(|e| format!("(not readable: {e})"), |r| r.formula),
                    }
                })
                .collect(),
        })
        .collect();
    ArchiveFile {
        format: ARCHIVE_FORMAT,
        generation,
        features,
        cells,
        chosen,
    }
}

/// What `archive.svg` draws.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct ArchivePlot {
    /// Title.
    pub title: String,
    /// The two axes: name, range and intervals.
    pub features: [(String, Feature); 2],
    /// The best mean return of each non-empty cell.
    pub best: Vec<(Cell, f64)>,
    /// The chosen policy's cell, when it has one.
    pub chosen: Option<Cell>,
}

/// A colour from dark blue (0) through green to yellow (1), a viridis-like scale that reads in grey too.
fn colour(t: f64) -> RGBColor {
    const STOPS: [(f64, [f64; 3]); 5] = [
        (0.0, [68.0, 1.0, 84.0]),
        (0.25, [59.0, 82.0, 139.0]),
        (0.5, [33.0, 145.0, 140.0]),
        (0.75, [94.0, 201.0, 98.0]),
        (1.0, [253.0, 231.0, 37.0]),
    ];
    let t = t.clamp(0.0, 1.0);
    let k = STOPS.iter().position(|s| s.0 >= t).unwrap_or(4).max(1);
    let (t0, a) = STOPS[k - 1];
    let (t1, b) = STOPS[k];
    let u = (t - t0) / (t1 - t0);
    let c = |i: usize| (a[i] + (b[i] - a[i]) * u).round() as u8;
    RGBColor(c(0), c(1), c(2))
}

/// Renders the heatmap as SVG text: one square per cell coloured by its best mean (empty cells white), a
/// colour scale with the extremes, and a red cross on the chosen policy's cell.
pub(crate) fn render(plot: &ArchivePlot) -> Result<String, String> {
    let e = |e: &dyn std::fmt::Display| e.to_string();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (760, 640)).into_drawing_area();
        root.fill(&WHITE).map_err(|x| e(&x))?;
        let (left, right) = root.split_horizontally(640);
        let [(xname, fx), (yname, fy)] = &plot.features;
        let (bx, by) = (f64::from(fx.bins), f64::from(fy.bins));
        let mut chart = ChartBuilder::on(&left)
            .caption(&plot.title, ("sans-serif", 18))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(fx.low..fx.high, fy.low..fy.high)
            .map_err(|x| e(&x))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(format!("mean |{xname}|"))
            .y_desc(format!("mean |{yname}|"))
            .draw()
            .map_err(|x| e(&x))?;
        let (lo, hi) = plot
            .best
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &(_, m)| {
                (l.min(m), h.max(m))
            });
        let span = if hi > lo { hi - lo } else { 1.0 };
        let corner = |c: Cell| {
            let (w, h) = ((fx.high - fx.low) / bx, (fy.high - fy.low) / by);
            let x0 = fx.low + w * f64::from(c[0]);
            let y0 = fy.low + h * f64::from(c[1]);
            ((x0, y0), (x0 + w, y0 + h))
        };
        chart
            .draw_series(plot.best.iter().map(|&(c, m)| {
                let (a, b) = corner(c);
                Rectangle::new([a, b], colour((m - lo) / span).filled())
            }))
            .map_err(|x| e(&x))?;
        let grey = RGBColor(200, 200, 200);
        chart
            .draw_series(plot.best.iter().map(|&(c, _)| {
                let (a, b) = corner(c);
                Rectangle::new([a, b], grey.stroke_width(1))
            }))
            .map_err(|x| e(&x))?;
        if let Some(c) = plot.chosen {
            let ((x0, y0), (x1, y1)) = corner(c);
            chart
                .draw_series(std::iter::once(Cross::new(
                    ((x0 + x1) / 2.0, (y0 + y1) / 2.0),
                    12,
                    RED.stroke_width(4),
                )))
                .map_err(|x| e(&x))?;
        }
        // The colour scale: 20 bands from the lowest best mean (bottom) to the highest (top).
        let mut scale = ChartBuilder::on(&right)
            .margin_top(50)
            .margin_bottom(60)
            .margin_right(10)
            .y_label_area_size(0)
            .build_cartesian_2d(0f64..1f64, 0f64..1f64)
            .map_err(|x| e(&x))?;
        scale
            .draw_series((0..20).map(|i| {
                let t = f64::from(i) / 20.0;
                Rectangle::new([(0.0, t), (0.35, t + 0.05)], colour(t + 0.025).filled())
            }))
            .map_err(|x| e(&x))?;
        let label = |v: f64| {
            if plot.best.is_empty() {
                "-".to_string()
            } else {
                format!("{v:.1}")
            }
        };
        let font = ("sans-serif", 13).into_font();
        for (y, text) in [(1.0, label(hi)), (0.0, label(lo))] {
            scale
                .draw_series(std::iter::once(Text::new(text, (0.4, y), font.clone())))
                .map_err(|x| e(&x))?;
        }
        right
            .draw_text("best mean", &font.clone().into_text_style(&right), (4, 28))
            .map_err(|x| e(&x))?;
        if plot.chosen.is_some() {
            let red = font.clone().color(&RED);
            right.draw_text("x: chosen", &red, (4, 600)).map_err(|x| e(&x))?;
        }
        root.present().map_err(|x| e(&x))?;
    }
    Ok(svg)
}

/// The files of a search's grid, in the order they are written, each as its name and its bytes (or why they
/// cannot be made): `archive.svg` once the run has chosen (`chosen`, the id of the chosen policy in the grid),
/// then `archive.json` always.
pub(crate) fn files<G: Genome>(
    grid: &Grid<G>,
    env: &gprl_core::envs::EnvSpec,
    shape: &Shape,
    generation: u32,
    chosen: Option<u64>,
) -> Vec<(&'static str, Result<Vec<u8>, String>)> {
    let features = &grid.features;
    let archive = &grid.archive;
    let mut out = Vec::new();
    if let Some(id) = chosen {
        let names = |f: &Feature| obs_name(&env.obs_names, f.index);
        let plot = ArchivePlot {
            title: format!("{}: best mean return per cell (generation {generation})", env.id),
            features: [(names(&features[0]), features[0]), (names(&features[1]), features[1])],
            best: archive
                .cells
                .iter()
                .map(|(&c, list)| (c, archive.members[list[0]].stats.mean))
                .collect(),
            chosen: grid.cell_of_policy(id),
        };
        out.push(("archive.svg", render(&plot).map(String::into_bytes)));
    }
    let file = archive_file(archive, features, env, shape, generation, chosen);
    out.push(("archive.json", serde_json::to_vec(&file).map_err(|e| e.to_string())));
    out
}
