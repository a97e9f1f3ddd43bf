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
    /// The y axis' label: which mean is drawn.
    pub y_label: String,
}

/// The front's line as a staircase: from each point along the complexity axis to the next one's complexity,
/// then up to its mean (a front holds no policy between two of its points, so no diagonal is on it).
fn staircase(front: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(front.len() * 2);
    for (i, &p) in front.iter().enumerate() {
        if i > 0 {
            out.push((p.0, front[i - 1].1));
        }
        out.push(p);
    }
    out
}

/// Renders the plot as SVG text.
pub(crate) fn render(plot: &ParetoPlot) -> Result<String, String> {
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
            // The major grid only: the minor one made the plot busy.
            .light_line_style(TRANSPARENT)
            .x_desc("complexity")
            .y_desc(plot.y_label.as_str())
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
            .draw_series(LineSeries::new(staircase(&front), BLUE))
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
pub(crate) fn write(dir: &RunDir, plot: &ParetoPlot) -> Result<(), OutputError> {
    let svg = render(plot).map_err(|message| OutputError::Plot {
        path: dir.file("pareto.svg").display().to_string(),
        message,
    })?;
    dir.write("pareto.svg", svg.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_front_is_drawn_as_a_staircase() {
        let front = [(1.0, 10.0), (3.0, 20.0), (7.0, 25.0)];
        assert_eq!(
            staircase(&front),
            [(1.0, 10.0), (3.0, 10.0), (3.0, 20.0), (7.0, 20.0), (7.0, 25.0)]
        );
        assert!(staircase(&[]).is_empty());
        let point = |complexity, mean| PlotPoint { complexity, mean };
        let svg = render(&ParetoPlot {
            title: "t".into(),
            population: vec![point(2, 5.0)],
            front: front.iter().map(|&(c, m)| point(c as u32, m)).collect(),
            chosen: point(3, 20.0),
            chosen_label: "chosen".into(),
            y_label: "mean training return".into(),
        })
        .unwrap();
        // The front's line is the blue one (the axes are black polylines too).
        let line = svg
            .lines()
            .find(|l| l.contains("<polyline") && l.contains("#0000FF"))
            .expect("the front's line");
        let points = line.split("points=\"").nth(1).unwrap().split('"').next().unwrap();
        assert_eq!(points.split_whitespace().count(), 5, "{line}");
        assert!(svg.contains("mean training return"));
    }
}
