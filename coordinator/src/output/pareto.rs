//! `pareto.svg`: mean return against complexity for the final population, its Pareto front joined by a
//! line, and the chosen policy marked (SVG backend only, no system fonts needed).

use plotters::prelude::*;

use super::{OutputError, RunDir};

/// One plotted policy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlotPoint {
    /// Complexity (x axis).
    pub complexity: u32,
    /// Mean return (y axis).
    pub mean: f64,
}

/// What to draw.
#[derive(Clone, Debug, PartialEq)]
pub struct ParetoPlot {
    /// Title, e.g. `CartPole-v1 (seed 0)`.
    pub title: String,
    /// The final population.
    pub population: Vec<PlotPoint>,
    /// The Pareto front, by increasing complexity.
    pub front: Vec<PlotPoint>,
    /// The chosen policy.
    pub chosen: PlotPoint,
    /// Its legend entry: `chosen`, or why it lies off the front.
    pub chosen_label: String,
}

/// Renders the plot as SVG text.
pub fn render(plot: &ParetoPlot) -> Result<String, String> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (800, 500)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let all = plot
            .population
            .iter()
            .chain(&plot.front)
            .chain(std::iter::once(&plot.chosen));
        let (mut x_max, mut y_min, mut y_max) = (1u32, f64::INFINITY, f64::NEG_INFINITY);
        for p in all {
            x_max = x_max.max(p.complexity);
            y_min = y_min.min(p.mean);
            y_max = y_max.max(p.mean);
        }
        let pad = ((y_max - y_min) * 0.05).max(1e-6);
        let mut chart = ChartBuilder::on(&root)
            .caption(&plot.title, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..f64::from(x_max) * 1.05 + 1.0, (y_min - pad)..(y_max + pad))
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("complexity")
            .y_desc("mean return")
            .draw()
            .map_err(|e| e.to_string())?;
        let grey = RGBColor(170, 170, 170);
        chart
            .draw_series(
                plot.population
                    .iter()
                    .map(|p| Circle::new((f64::from(p.complexity), p.mean), 3, grey.filled())),
            )
            .map_err(|e| e.to_string())?
            .label("population")
            .legend(move |(x, y)| Circle::new((x, y), 3, grey.filled()));
        let front: Vec<(f64, f64)> = plot.front.iter().map(|p| (f64::from(p.complexity), p.mean)).collect();
        chart
            .draw_series(LineSeries::new(front.clone(), BLUE))
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(front.iter().map(|&(x, y)| Circle::new((x, y), 4, BLUE.filled())))
            .map_err(|e| e.to_string())?
            .label("Pareto front")
            .legend(|(x, y)| Circle::new((x, y), 4, BLUE.filled()));
        let c = (f64::from(plot.chosen.complexity), plot.chosen.mean);
        chart
            .draw_series(std::iter::once(Cross::new(c, 9, RED.stroke_width(3))))
            .map_err(|e| e.to_string())?
            .label(plot.chosen_label.as_str())
            .legend(|(x, y)| Cross::new((x, y), 6, RED.stroke_width(3)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(svg)
}

/// Writes `pareto.svg`.
pub fn write(dir: &RunDir, plot: &ParetoPlot) -> Result<(), OutputError> {
    let svg = render(plot).map_err(|message| OutputError::Plot {
        path: dir.file("pareto.svg").display().to_string(),
        message,
    })?;
    dir.write("pareto.svg", svg.as_bytes())
}
