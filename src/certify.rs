//! The certification pipeline (`netlyap certify`).

use std::path::Path;

use nalgebra::DMatrix;
use num_traits::ToPrimitive;

use crate::certificate::Certificate;
use crate::network::Gains;
use crate::problem::Problem;

/// Read the gains K_i from a certificate about `problem` (for `simulate --gains-from`).
pub fn gains_from_certificate(problem: &Problem, path: &Path) -> Result<Gains, String> {
    let f = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{f}: cannot read: {e}"))?;
    let cert: Certificate = serde_json::from_str(&text).map_err(|e| format!("{f}:{}:{}: {e}", e.line(), e.column()))?;
    if cert.nodes.len() != problem.nodes.len() {
        return Err(format!("{f}: the certificate has {} nodes, the problem {}", cert.nodes.len(), problem.nodes.len()));
    }
    let mut out = Vec::new();
    for (n, c) in problem.nodes.iter().zip(&cert.nodes) {
        let k = crate::storage::mat_from_wire(&c.gain).map_err(|e| format!("{f}: node {} gain: {e}", n.name))?;
        let (r, cols) = (n.secondary.len(), n.outputs.len());
        if k.len() != r || k.iter().any(|row| row.len() != cols) {
            return Err(format!("{f}: node {} gain must be {r}x{cols}", n.name));
        }
        let flat: Vec<f64> = k.iter().flatten().map(|q| q.to_f64().unwrap_or(0.0)).collect();
        out.push(DMatrix::from_row_slice(r, cols, &flat));
    }
    Ok(Some(out))
}
