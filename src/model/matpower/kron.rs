//! The bus admittance matrix, Kron reduction to the PCC buses, and power injections.

use super::*;

// ------------------------------------------------------------------------------------------
// Admittance matrix, Kron reduction, injections
// ------------------------------------------------------------------------------------------

/// The bus admittance matrix `Y = G + jB` of `case`, per unit, buses in file order (see the
/// module doc for the branch model). Bus shunts `(Gs + jBs)/baseMVA` are always included; with
/// `load_shunts`, each load also adds `(Pd − jQd)/baseMVA` to its diagonal: the constant
/// impedance that draws `Pd + jQd` at 1 p.u. (as `kron.py --load-shunts`).
///
/// # Panics
///
/// If a branch names a bus that is not in `case.buses`. A case from [`parse_case`] never
/// does; check a case built in memory with [`Case::validate`] ([`reduce_case`] does).
pub fn admittance(case: &Case, load_shunts: bool) -> DMatrix<Complex<f64>> {
    let n = case.buses.len();
    let index = case.bus_index();
    let mut y = DMatrix::<Complex<f64>>::zeros(n, n);
    for br in case.branches.iter().filter(|br| br.status) {
        let (Some(&f), Some(&t)) = (index.get(&br.from), index.get(&br.to)) else {
            panic!(
                "admittance: branch {} -> {} names a bus not in the case (run Case::validate)",
                br.from, br.to
            );
        };
        let ratio = if br.ratio == 0.0 { 1.0 } else { br.ratio };
        let tap = Complex::from_polar(ratio, br.angle_deg.to_radians());
        let ys = Complex::new(1.0, 0.0) / Complex::new(br.r, br.x);
        let ytt = ys + Complex::new(0.0, br.b / 2.0);
        y[(f, f)] += ytt / tap.norm_sqr();
        y[(t, t)] += ytt;
        y[(f, t)] -= ys / tap.conj();
        y[(t, f)] -= ys / tap;
    }
    for (i, bus) in case.buses.iter().enumerate() {
        y[(i, i)] += Complex::new(bus.gs, bus.bs) / case.base_mva;
        if load_shunts {
            y[(i, i)] += Complex::new(bus.pd, -bus.qd) / case.base_mva;
        }
    }
    y
}

/// Buses not connected to any kept bus through nonzero off-diagonal entries, ascending.
pub(super) fn stranded(y: &DMatrix<Complex<f64>>, is_kept: &[bool]) -> Vec<usize> {
    let n = y.nrows();
    let mut reached = is_kept.to_vec();
    let mut stack: Vec<usize> = (0..n).filter(|&i| is_kept[i]).collect();
    while let Some(i) = stack.pop() {
        for j in 0..n {
            if !reached[j] && (y[(i, j)] != Complex::ZERO || y[(j, i)] != Complex::ZERO) {
                reached[j] = true;
                stack.push(j);
            }
        }
    }
    (0..n).filter(|&i| !reached[i]).collect()
}

/// Kron reduction `Y_red = Y_pp − Y_pi Y_ii⁻¹ Y_ip` of `y` onto the buses `keep` (matrix
/// indices), rows and columns of the result in the order of `keep`.
///
/// `Y_ii⁻¹ Y_ip` is computed by an LU factorization with partial pivoting (no explicit
/// inverse). If `y` is symmetric (a reciprocal network: no phase shifters) the result is
/// symmetrized, `(Y_red + Y_redᵀ)/2`, which removes round-off asymmetry; a network with phase
/// shifters is not reciprocal and its reduction is returned as computed.
///
/// # Errors
///
/// [`MatpowerError::InvalidKeep`] if `y` is not square or has non-finite entries, or `keep`
/// is empty, repeats an index or has one out of range; [`MatpowerError::Island`] if some
/// eliminated buses have no path of nonzero admittances to a kept bus (an island with no kept
/// bus: it would vanish from the reduction, and `Y_ii` is singular unless it has shunts);
/// [`MatpowerError::Singular`] if an LU pivot of `Y_ii` is zero to round-off
/// (`|u_kk| ≤ 16·m·ε·max|Y_ii|`) or the result is not finite.
pub fn kron_reduce(
    y: &DMatrix<Complex<f64>>,
    keep: &[usize],
) -> Result<DMatrix<Complex<f64>>, MatpowerError> {
    let bad = |m: String| Err(MatpowerError::InvalidKeep(m));
    let n = y.nrows();
    if y.ncols() != n {
        return bad(format!("the matrix is {}x{}, not square", n, y.ncols()));
    }
    if keep.is_empty() {
        return bad("no bus to keep".into());
    }
    let mut is_kept = vec![false; n];
    for &k in keep {
        if k >= n {
            return bad(format!("index {k} is out of range for a {n}x{n} matrix"));
        }
        if is_kept[k] {
            return bad(format!("index {k} is kept twice"));
        }
        is_kept[k] = true;
    }
    if y.iter().any(|z| !(z.re.is_finite() && z.im.is_finite())) {
        return bad("the matrix has non-finite entries".into());
    }
    let lost = stranded(y, &is_kept);
    if !lost.is_empty() {
        return Err(MatpowerError::Island {
            indices: lost,
            ids: Vec::new(),
        });
    }

    let elim: Vec<usize> = (0..n).filter(|&i| !is_kept[i]).collect();
    let (p, m) = (keep.len(), elim.len());
    let block = |rows: &[usize], cols: &[usize]| {
        DMatrix::from_fn(rows.len(), cols.len(), |a, b| y[(rows[a], cols[b])])
    };
    let mut red = block(keep, keep);
    if m > 0 {
        let y_ii = block(&elim, &elim);
        let y_ip = block(&elim, keep);
        let y_pi = block(keep, &elim);
        let scale = y_ii.iter().fold(0.0f64, |acc, z| acc.max(z.norm()));
        let tol = PIVOT_TOL_FACTOR * m as f64 * f64::EPSILON * scale;
        let lu = y_ii.lu();
        let u = lu.u();
        // Partial pivoting permutes rows only, so pivot k belongs to eliminated column k.
        if let Some(k) = (0..m).find(|&k| {
            let pivot = u[(k, k)].norm();
            pivot.is_nan() || pivot <= tol
        }) {
            return Err(MatpowerError::Singular {
                index: elim[k],
                id: None,
            });
        }
        let Some(x) = lu.solve(&y_ip) else {
            return Err(MatpowerError::Singular {
                index: elim[0],
                id: None,
            });
        };
        red -= y_pi * x;
        if red.iter().any(|z| !(z.re.is_finite() && z.im.is_finite())) {
            return Err(MatpowerError::Singular {
                index: elim[0],
                id: None,
            });
        }
    }
    let ymax = y.iter().fold(0.0f64, |acc, z| acc.max(z.norm()));
    let asym = (0..n)
        .flat_map(|i| (0..i).map(move |j| (i, j)))
        .fold(0.0f64, |acc, (i, j)| {
            acc.max((y[(i, j)] - y[(j, i)]).norm())
        });
    if asym <= SYMMETRY_TOL * ymax {
        let t = red.transpose();
        red = (red + t).map(|z| z * 0.5);
    }
    debug_assert_eq!(red.shape(), (p, p));
    Ok(red)
}

/// Power injections `P_i + jQ_i = V_i·conj(Σ_k Y_ik V_k)`, `V_i = E_i e^{jδ_i}`, for
/// `Y = G + jB`; angles `delta_rad` in **radians**, magnitudes `e` in p.u. Equivalently
/// `P_i = Σ_k E_iE_k (G_ik cos δ_ik + B_ik sin δ_ik)`,
/// `Q_i = Σ_k E_iE_k (G_ik sin δ_ik − B_ik cos δ_ik)`, `δ_ik = δ_i − δ_k`.
///
/// # Panics
///
/// If `g`, `b` are not both `n×n` with `n = delta_rad.len() = e.len()` (a programming error,
/// not an input error).
pub fn injections(
    g: &DMatrix<f64>,
    b: &DMatrix<f64>,
    delta_rad: &[f64],
    e: &[f64],
) -> (Vec<f64>, Vec<f64>) {
    let n = e.len();
    assert!(
        delta_rad.len() == n && g.shape() == (n, n) && b.shape() == (n, n),
        "injections: G {:?}, B {:?}, {} angles and {} magnitudes do not agree",
        g.shape(),
        b.shape(),
        delta_rad.len(),
        n
    );
    let v: Vec<Complex<f64>> = e
        .iter()
        .zip(delta_rad)
        .map(|(&m, &d)| Complex::from_polar(m, d))
        .collect();
    let mut p = Vec::with_capacity(n);
    let mut q = Vec::with_capacity(n);
    for i in 0..n {
        let current: Complex<f64> = (0..n)
            .map(|k| Complex::new(g[(i, k)], b[(i, k)]) * v[k])
            .sum();
        let s = v[i] * current.conj();
        p.push(s.re);
        q.push(s.im);
    }
    (p, q)
}

/// A case Kron-reduced to its PCC buses: `Y_red = G + jB`, per unit, rows and columns in the
/// order of `pcc_ids` (microgrid order).
#[derive(Debug, Clone, PartialEq)]
pub struct ReducedNetwork {
    /// MATPOWER bus numbers of the kept buses, in matrix order.
    pub pcc_ids: Vec<u32>,
    /// Conductance matrix `Re(Y_red)`.
    pub g: DMatrix<f64>,
    /// Susceptance matrix `Im(Y_red)`.
    pub b: DMatrix<f64>,
}

impl ReducedNetwork {
    /// The complex reduced admittance matrix `G + jB`.
    pub fn y(&self) -> DMatrix<Complex<f64>> {
        self.g.zip_map(&self.b, Complex::new)
    }

    /// [`injections`] of this network (angles in radians).
    ///
    /// # Panics
    ///
    /// If `delta_rad` or `e` does not have one entry per PCC.
    pub fn injections(&self, delta_rad: &[f64], e: &[f64]) -> (Vec<f64>, Vec<f64>) {
        injections(&self.g, &self.b, delta_rad, e)
    }
}

/// Build the admittance matrix of `case` ([`admittance`]) and Kron-reduce it onto the buses
/// `pcc_ids` (MATPOWER numbers, kept in this order) ([`kron_reduce`]).
///
/// # Errors
///
/// [`MatpowerError::InvalidCase`] if the case fails [`Case::validate`];
/// [`MatpowerError::UnknownPcc`] / [`MatpowerError::RepeatedPcc`] for a PCC id that is not a
/// bus or is listed twice; [`MatpowerError::InvalidKeep`] for an empty list; and the errors of
/// [`kron_reduce`], with bus numbers filled in.
pub fn reduce_case(
    case: &Case,
    pcc_ids: &[u32],
    load_shunts: bool,
) -> Result<ReducedNetwork, MatpowerError> {
    case.validate()?;
    let index = case.bus_index();
    let mut keep = Vec::with_capacity(pcc_ids.len());
    for (n, &id) in pcc_ids.iter().enumerate() {
        let Some(&k) = index.get(&id) else {
            return Err(MatpowerError::UnknownPcc(id));
        };
        if pcc_ids[..n].contains(&id) {
            return Err(MatpowerError::RepeatedPcc(id));
        }
        keep.push(k);
    }
    let y = admittance(case, load_shunts);
    let red = kron_reduce(&y, &keep).map_err(|e| match e {
        MatpowerError::Island { indices, .. } => MatpowerError::Island {
            ids: indices.iter().map(|&i| case.buses[i].id).collect(),
            indices,
        },
        MatpowerError::Singular { index, .. } => MatpowerError::Singular {
            index,
            id: Some(case.buses[index].id),
        },
        other => other,
    })?;
    Ok(ReducedNetwork {
        pcc_ids: pcc_ids.to_vec(),
        g: red.map(|z| z.re),
        b: red.map(|z| z.im),
    })
}

// ------------------------------------------------------------------------------------------
