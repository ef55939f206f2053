//! PNG plots of a run (plotters, bitmap backend): the paths seen from above
//! and from the side, reference (thin) against truth (thick), one colour per
//! agent. Text needs a TrueType font: DejaVu Sans is looked up in the usual
//! system folders (or `SWARM_PLOT_FONT`); without one the plot has no labels.

use anyhow::{anyhow, Context, Result};
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::OnceLock;

const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Register a sans-serif font once; `false` if none could be found.
pub fn font_available() -> bool {
    static OK: OnceLock<bool> = OnceLock::new();
    *OK.get_or_init(|| {
        let mut paths: Vec<String> = FONT_PATHS.iter().map(|s| s.to_string()).collect();
        if let Ok(p) = std::env::var("SWARM_PLOT_FONT") {
            paths.insert(0, p);
        }
        for p in paths {
            if let Ok(bytes) = std::fs::read(&p) {
                let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, leaked).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

/// A view: caption, x range, y range, projection of a 3-D point.
type View = (
    &'static str,
    (f64, f64),
    (f64, f64),
    fn(&(f64, f64, f64)) -> (f64, f64),
);

#[derive(Default)]
struct Track {
    truth: Vec<(f64, f64, f64)>,
    reference: Vec<(f64, f64, f64)>,
}

fn read_tracks(csv: &Path) -> Result<BTreeMap<u32, Track>> {
    let text =
        std::fs::read_to_string(csv).with_context(|| format!("reading {}", csv.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .ok_or_else(|| anyhow!("empty telemetry"))?
        .split(',')
        .collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .ok_or_else(|| anyhow!("telemetry has no column {name}"))
    };
    let (ci, cx, cy, cz, crx, cry, crz) = (
        col("id")?,
        col("x")?,
        col("y")?,
        col("z")?,
        col("rx")?,
        col("ry")?,
        col("rz")?,
    );
    let mut tracks: BTreeMap<u32, Track> = BTreeMap::new();
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() < header.len() {
            continue;
        }
        let Ok(id) = f[ci].parse::<u32>() else {
            continue;
        };
        let num = |i: usize| f[i].parse::<f64>().ok().filter(|v| v.is_finite());
        let t = tracks.entry(id).or_default();
        if let (Some(x), Some(y), Some(z)) = (num(cx), num(cy), num(cz)) {
            t.truth.push((x, y, z));
        }
        if let (Some(x), Some(y), Some(z)) = (num(crx), num(cry), num(crz)) {
            t.reference.push((x, y, z));
        }
    }
    Ok(tracks)
}

fn range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(0.1);
    (lo - pad, hi + pad)
}

/// Plot the paths in `telemetry.csv` into a 1400×700 PNG.
pub fn plot_paths(telemetry: &Path, png: &Path, title: &str) -> Result<()> {
    let tracks = read_tracks(telemetry)?;
    let labels = font_available();
    let root = BitMapBackend::new(png, (1400, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let root = if labels {
        root.titled(
            &format!("{title}: paths (thick = truth, thin = reference)"),
            ("sans-serif", 22),
        )
        .map_err(|e| anyhow!("{e}"))?
    } else {
        root
    };
    let panels = root.split_evenly((1, 2));
    let all = || {
        tracks
            .values()
            .flat_map(|t| t.truth.iter().chain(t.reference.iter()))
    };
    let (x0, x1) = range(all().map(|p| p.0));
    let (y0, y1) = range(all().map(|p| p.1));
    let (z0, z1) = range(all().map(|p| p.2));
    let views: [View; 2] = [
        ("top view: x [m] / y [m]", (x0, x1), (y0, y1), |p| {
            (p.0, p.1)
        }),
        (
            "side view: x [m] / z [m]",
            (x0, x1),
            (z0.min(0.0), z1),
            |p| (p.0, p.2),
        ),
    ];
    for (panel, (name, xr, yr, proj)) in panels.iter().zip(views) {
        let mut b = ChartBuilder::on(panel);
        b.margin(15);
        if labels {
            b.caption(name, ("sans-serif", 18))
                .x_label_area_size(35)
                .y_label_area_size(50);
        }
        let mut chart = b
            .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
            .map_err(|e| anyhow!("{e}"))?;
        if labels {
            chart.configure_mesh().draw().map_err(|e| anyhow!("{e}"))?;
        }
        for (k, t) in tracks.values().enumerate() {
            let color = Palette99::pick(k).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    t.reference.iter().map(proj),
                    color.mix(0.6).stroke_width(1),
                ))
                .map_err(|e| anyhow!("{e}"))?;
            chart
                .draw_series(LineSeries::new(
                    t.truth.iter().map(proj),
                    color.stroke_width(3),
                ))
                .map_err(|e| anyhow!("{e}"))?;
        }
    }
    root.present()
        .map_err(|e| anyhow!("writing {}: {e}", png.display()))?;
    Ok(())
}
