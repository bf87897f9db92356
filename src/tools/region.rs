//! `netlyap region`: a figure of certified regions, projected on two states (the others 0),
//! with a simulated trajectory of the true network.

use std::path::Path;

use crate::model::network::{Coupling, Network};
use crate::model::problem::Problem;
use crate::tools::cli::CliError;
use crate::tools::simulate::{self, SimOptions};

type R = Result<(), CliError>;

/// A certificate's region Ω_c = {x ∈ X : Σ V_i(x_i) ≤ c}, evaluated in f64 (for figures
/// only; the claim itself is the checker's).
struct Region {
    label: String,
    /// A region of either kind in f64 (basin.rs).
    r: crate::tools::basin::RegionF64,
}

impl Region {
    fn load(p: &Problem, path: &Path) -> Result<Region, CliError> {
        let f = path.display().to_string();
        let cert = crate::tools::basin::read_any_certificate(path).map_err(CliError::input)?;
        let r = crate::tools::basin::RegionF64::of_any(p, &cert)
            .map_err(|e| CliError::input(format!("{f}: {e}")))?;
        Ok(Region {
            label: format!(
                "{} ({})",
                cert.mode(),
                path.file_name()
                    .map_or(f.clone(), |n| n.to_string_lossy().into_owned())
            ),
            r,
        })
    }

    fn contains(&self, p: &Problem, x: &[f64]) -> bool {
        self.r.contains(p, x)
    }
}

/// `netlyap region PROBLEM CERT... --x NAME --y NAME -o STEM`: the projection of the
/// certified regions on a plane through the origin (other states 0), with a simulated
/// trajectory from near the first region's boundary. Writes STEM.svg and STEM.png.
pub fn region(
    path: &Path,
    certs: &[std::path::PathBuf],
    xname: &str,
    yname: &str,
    grid: usize,
    stem: &Path,
) -> R {
    let p = Problem::from_file(path)?;
    let names = p.state_names();
    let ix = names.iter().position(|n| n == xname).ok_or_else(|| {
        CliError::input(format!("--x {xname}: no such state ({})", names.join(", ")))
    })?;
    let iy = names
        .iter()
        .position(|n| n == yname)
        .ok_or_else(|| CliError::input(format!("--y {yname}: no such state")))?;
    if certs.is_empty() {
        return Err(CliError::input("give at least one certificate"));
    }
    let regions = certs
        .iter()
        .map(|c| Region::load(&p, c))
        .collect::<Result<Vec<_>, _>>()?;
    let n = p.n_states();
    let dom = |k: usize| {
        let (node, j) = p
            .nodes
            .iter()
            .enumerate()
            .flat_map(|(i, nd)| (0..nd.states.len()).map(move |j| (i, j)))
            .nth(k)
            .unwrap_or((0, 0));
        let [l, h] = &p.nodes[node].domain[j];
        (
            num_traits::ToPrimitive::to_f64(l).unwrap_or(-1.0),
            num_traits::ToPrimitive::to_f64(h).unwrap_or(1.0),
        )
    };
    let ((xl, xh), (yl, yh)) = (dom(ix), dom(iy));
    let g = grid.clamp(10, 1000);
    let xs: Vec<f64> = (0..g)
        .map(|k| xl + (xh - xl) * k as f64 / (g - 1) as f64)
        .collect();
    let ys: Vec<f64> = (0..g)
        .map(|k| yl + (yh - yl) * k as f64 / (g - 1) as f64)
        .collect();
    let point = |a: f64, b: f64| {
        let mut x = vec![0.0; n];
        x[ix] = a;
        x[iy] = b;
        x
    };
    let inside: Vec<Vec<bool>> = xs
        .iter()
        .map(|&a| {
            ys.iter()
                .map(|&b| regions[0].contains(&p, &point(a, b)))
                .collect()
        })
        .collect();
    let grid = crate::tools::plot::RegionGrid {
        x: xs,
        y: ys,
        inside,
    };
    // Boundaries by bisection along rays.
    let rmax = 10.0 * (xh - xl).max(yh - yl);
    let mut contours: Vec<(String, Vec<(f64, f64)>)> = regions
        .iter()
        .map(|r| {
            (
                format!("boundary of Omega_c, {}", r.label),
                r.r.boundary(&p, ix, iy, rmax),
            )
        })
        .collect();
    // A trajectory of the true network from 95% of the first region's boundary at 45°.
    let net = Network::new(&p, &None, &Coupling::True).map_err(CliError::failed)?;
    let (bx, by) = contours[0].1[45];
    let x0 = point(0.95 * bx, 0.95 * by);
    if let Ok(traj) = simulate::simulate(
        |_t, x, dx| net.eval(x, dx),
        &x0,
        &SimOptions {
            t_end: 30.0,
            ..SimOptions::default()
        },
    ) {
        contours.push((
            "trajectory of the true network".into(),
            traj.x.iter().map(|x| (x[ix], x[iy])).collect(),
        ));
    }
    let outline = regions[0].r.boxes().to_vec();
    let bx_of = |k: usize| outline[k];
    let outline = Some([bx_of(ix)[0], bx_of(ix)[1], bx_of(iy)[0], bx_of(iy)[1]]);
    let title = format!(
        "{}: certified region, projection on ({xname}, {yname}), other states 0",
        p.name
    );
    let fill_label = format!("Omega_c, {}", regions[0].label);
    crate::tools::plot::plot_region(
        stem,
        &title,
        xname,
        yname,
        &grid,
        &fill_label,
        outline,
        &contours,
    )
    .map_err(|e| CliError::failed(format!("cannot plot: {e}")))?;
    eprintln!("wrote {}.svg and {}.png", stem.display(), stem.display());
    Ok(())
}
