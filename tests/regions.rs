//! The certified regions against simulation (issue 11): points sampled uniformly in every
//! committed certificate's Ω_c converge in a simulation of the true network (with the
//! certificate's gains), and Σ V_i (a central certificate's V) does not increase along any
//! of them.

use netlyap::model::problem::Problem;
use netlyap::tools::basin::{coverage, read_any_certificate, BasinOptions, RegionF64};

use crate::common::repo;

#[test]
fn points_sampled_in_each_certified_region_converge() {
    let mut checked = 0;
    for case in ["mg3", "mg4", "ieee123", "vdp-ring2", "feeder20"] {
        let dir = repo(&format!("certificates/{case}"));
        let p = Problem::from_file(&dir.join("problem.toml")).unwrap();
        let mut certs: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|f| f.to_string_lossy().ends_with(".cert.json"))
            .collect();
        certs.sort();
        for c in certs {
            let cert = read_any_certificate(&c).unwrap();
            let r = RegionF64::of_any(&p, &cert).unwrap();
            let opts = BasinOptions {
                inside: 16,
                ..BasinOptions::default()
            };
            let cov = coverage(&p, &r, &opts).unwrap();
            let (n, conv, mono) = cov.inside;
            assert!(n >= 8, "{}: only {n} points sampled inside", c.display());
            assert_eq!(conv, n, "{}: a point of Ω_c did not converge", c.display());
            assert_eq!(
                mono,
                n,
                "{}: Σ V_i increased along a trajectory",
                c.display()
            );
            assert!(cov.log_share_domain.is_finite(), "{}", c.display());
            checked += 1;
        }
    }
    assert!(checked >= 10, "{checked} certificates");
}
