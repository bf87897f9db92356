use super::*;
use std::time::Instant;

const DATA: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/data/ieee123");

/// Jena et al. (2022), case III set points.
const DELTA_DEG: [f64; 5] = [0.0, 0.233, 0.110, 0.158, 0.052];
const E_STAR: [f64; 5] = [1.0, 1.003, 1.0, 1.003, 0.999];

fn delta_rad() -> Vec<f64> {
    DELTA_DEG.iter().map(|d| d.to_radians()).collect()
}

fn case_from_file() -> Case {
    let path = format!("{DATA}/case_ieee123.m");
    read_case(Path::new(&path)).unwrap_or_else(|e| panic!("{e}"))
}

fn json() -> serde_json::Value {
    let path = format!("{DATA}/ieee123_5mg.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).expect("JSON")
}

fn json_matrix(v: &serde_json::Value) -> DMatrix<f64> {
    let rows = v.as_array().expect("rows");
    let n = rows.len();
    DMatrix::from_fn(n, n, |i, k| rows[i][k].as_f64().expect("number"))
}

fn json_vec(v: &serde_json::Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .fold(0.0, |acc, (x, y)| acc.max((x - y).abs()))
}

#[test]
fn ieee123_case_shape() {
    let case = case_from_file();
    assert_eq!(case, ieee123_case().unwrap(), "embedded copy differs");
    assert_eq!(case.base_mva, 1.0);
    assert_eq!(case.buses.len(), 56);
    assert_eq!(case.branches.len(), 55);
    let pd: f64 = case.buses.iter().map(|b| b.pd).sum();
    let qd: f64 = case.buses.iter().map(|b| b.qd).sum();
    assert!(
        (pd - 3.49).abs() < 1e-12 && (qd - 1.92).abs() < 1e-12,
        "{pd} {qd}"
    );
    assert_eq!(case.buses[55].id, 56);
    assert_eq!(case.buses[55].bus_type, 3);
    let br = &case.branches[0];
    assert_eq!((br.from, br.to), (56, 1));
    assert_eq!(br.r, 0.0013398623);
    assert_eq!(br.b, 3.02770271595392E-008);
    assert!(br.status && br.ratio == 0.0 && br.angle_deg == 0.0);
    assert_eq!(case.bus_index()[&56], 55);
}

/// (a) Reduced Y at the default PCCs equals kron.py's JSON.
#[test]
fn ieee123_reduced_matches_json() {
    let t0 = Instant::now();
    let case = case_from_file();
    let red = reduce_case(&case, &ieee123_default_pcc(), false).unwrap();
    let j = json();
    assert_eq!(j["load_shunts"], serde_json::Value::Bool(false));
    let pcc: Vec<u32> = json_vec(&j["pcc_matpower"])
        .iter()
        .map(|&x| x as u32)
        .collect();
    assert_eq!(red.pcc_ids, pcc);
    let (g, b) = (json_matrix(&j["G"]), json_matrix(&j["B"]));
    assert_eq!(red.g.shape(), (5, 5));
    let ymax = g.zip_map(&b, |x, y| x.hypot(y)).max();
    let mut worst: f64 = 0.0;
    for i in 0..5 {
        for k in 0..5 {
            let err = Complex::new(red.g[(i, k)] - g[(i, k)], red.b[(i, k)] - b[(i, k)]).norm();
            worst = worst.max(err / ymax);
            if g[(i, k)] == 0.0 && b[(i, k)] == 0.0 {
                assert!(
                    red.g[(i, k)].abs() <= 1e-9 * ymax && red.b[(i, k)].abs() <= 1e-9 * ymax,
                    "({i},{k}) should be zero: {} {}",
                    red.g[(i, k)],
                    red.b[(i, k)]
                );
            }
        }
    }
    eprintln!(
        "ieee123 Y_red vs JSON: max |dY|/max|Y| = {worst:.3e} (max|Y| = {ymax:.3}), {:?}",
        t0.elapsed()
    );
    assert!(worst <= 1e-9, "relative error {worst:e}");
    assert_eq!(red.g, red.g.transpose(), "G not symmetric");
    assert_eq!(red.b, red.b.transpose(), "B not symmetric");
}

/// (b) P, Q at the paper's set points equal the JSON's derived P*, Q*.
#[test]
fn ieee123_injections_match_json() {
    let red = reduce_case(&case_from_file(), &ieee123_default_pcc(), false).unwrap();
    let (p, q) = red.injections(&delta_rad(), &E_STAR);
    let j = json();
    assert_eq!(json_vec(&j["set_points"]["delta_deg"]), DELTA_DEG);
    assert_eq!(json_vec(&j["set_points"]["E"]), E_STAR);
    let (dp, dq) = (
        max_abs_diff(&p, &json_vec(&j["P"])),
        max_abs_diff(&q, &json_vec(&j["Q"])),
    );
    eprintln!("ieee123 P, Q vs JSON: max |dP| = {dp:.3e}, max |dQ| = {dq:.3e}");
    assert!(dp <= 1e-9 && dq <= 1e-9, "{dp:e} {dq:e}");
    // Losses (README §5): ΣP = 0.0033, ΣQ = 0.0067.
    let (sp, sq): (f64, f64) = (p.iter().sum(), q.iter().sum());
    assert!(
        (sp - 0.0033).abs() < 5e-5 && (sq - 0.0067).abs() < 5e-5,
        "{sp} {sq}"
    );
}

/// (c) `--load-shunts` values printed in README §5.
#[test]
fn ieee123_load_shunts_match_readme() {
    let red = reduce_case(&case_from_file(), &ieee123_default_pcc(), true).unwrap();
    let (p, q) = red.injections(&delta_rad(), &E_STAR);
    let p_ref = [-0.003, 1.400, 0.178, 2.437, -0.516];
    let q_ref = [0.145, 0.770, -0.121, 1.678, -0.537];
    let (dp, dq) = (max_abs_diff(&p, &p_ref), max_abs_diff(&q, &q_ref));
    assert!(dp <= 1e-3 && dq <= 1e-3, "P {p:?} Q {q:?}");
    let sp: f64 = p.iter().sum();
    assert!((sp - 3.496).abs() <= 1e-3, "ΣP = {sp}");
}

/// The trigonometric form of the injections agrees with the complex form.
#[test]
fn injections_trig_form() {
    let red = reduce_case(&case_from_file(), &ieee123_default_pcc(), false).unwrap();
    let (d, e) = (delta_rad(), E_STAR);
    let (p, q) = red.injections(&d, &e);
    for i in 0..5 {
        let (mut pi, mut qi) = (0.0, 0.0);
        for k in 0..5 {
            let (s, c) = (d[i] - d[k]).sin_cos();
            let (g, b) = (red.g[(i, k)], red.b[(i, k)]);
            pi += e[i] * e[k] * (g * c + b * s);
            qi += e[i] * e[k] * (g * s - b * c);
        }
        assert!((p[i] - pi).abs() < 1e-11 && (q[i] - qi).abs() < 1e-11);
    }
}

/// Two buses, one line y = g − jb: P1 = E1² g − E1E2(g cos δ − b sin δ), and so on.
#[test]
fn injections_two_bus_by_hand() {
    let (gl, bl) = (0.4, 0.9);
    let g = DMatrix::from_row_slice(2, 2, &[gl, -gl, -gl, gl]);
    let b = DMatrix::from_row_slice(2, 2, &[-bl, bl, bl, -bl]);
    let (d, e1, e2) = (0.3f64, 1.02, 0.97);
    let (p, q) = injections(&g, &b, &[d, 0.0], &[e1, e2]);
    let (s, c) = d.sin_cos();
    assert!((p[0] - (e1 * e1 * gl - e1 * e2 * (gl * c - bl * s))).abs() < 1e-14);
    assert!((q[0] - (e1 * e1 * bl - e1 * e2 * (gl * s + bl * c))).abs() < 1e-14);
    // Power flowing out of bus 1 minus power arriving at bus 2 = series loss g|V1 − V2|².
    let dv = Complex::from_polar(e1, d) - Complex::from_polar(e2, 0.0);
    assert!((p[0] + p[1] - gl * dv.norm_sqr()).abs() < 1e-14);
    assert!((q[0] + q[1] - bl * dv.norm_sqr()).abs() < 1e-14);
}

fn case_text(bus_rows: &str, branch_rows: &str) -> String {
    format!(
        "function mpc = t\nmpc.version = '2';\nmpc.baseMVA = 1;\nmpc.bus = [\n{bus_rows}];\n\
         mpc.branch = [\n{branch_rows}];\n"
    )
}

fn bus_row(id: u32) -> String {
    format!("{id} 1 0 0 0 0 1 1 0 4.16 1 1.1 0.9;\n")
}

fn line_row(f: u32, t: u32, r: f64, x: f64) -> String {
    format!("{f} {t} {r} {x} 0 0 0 0 0 0 1 -360 360;\n")
}

/// (d) Kron reduction of a 2-line path onto its ends is the series combination.
#[test]
fn three_bus_path_is_series_line() {
    // Exact in binary: z1 = z2 = 1 (resistive), y_series = 1/2.
    let text = case_text(
        &(bus_row(1) + &bus_row(2) + &bus_row(3)),
        &(line_row(1, 2, 1.0, 0.0) + &line_row(2, 3, 1.0, 0.0)),
    );
    let case = parse_case(&text, "path.m").unwrap();
    let red = reduce_case(&case, &[1, 3], false).unwrap();
    assert_eq!(
        red.g,
        DMatrix::from_row_slice(2, 2, &[0.5, -0.5, -0.5, 0.5])
    );
    assert_eq!(red.b, DMatrix::zeros(2, 2));

    // General complex impedances: y = 1/(z1 + z2), to round-off; keep order respected.
    let (z1, z2) = (Complex::new(0.03, 0.11), Complex::new(0.07, 0.05));
    let text = case_text(
        &(bus_row(10) + &bus_row(20) + &bus_row(30)),
        &(line_row(10, 20, z1.re, z1.im) + &line_row(30, 20, z2.re, z2.im)),
    );
    let case = parse_case(&text, "path.m").unwrap();
    let red = reduce_case(&case, &[30, 10], false).unwrap();
    let y = Complex::new(1.0, 0.0) / (z1 + z2);
    let want = DMatrix::from_row_slice(2, 2, &[y, -y, -y, y]);
    let err = (red.y() - want).map(|z| z.norm()).max();
    assert!(err <= 1e-14 * y.norm(), "{err:e}");
    assert_eq!(red.pcc_ids, vec![30, 10]);
}

/// π model with tap and phase shift, bus shunts, load shunts, out-of-service branches.
#[test]
fn admittance_pi_tap_shift_shunts() {
    let text = "mpc.baseMVA = 100;\nmpc.bus = [\n\
        1 3 50 20 10 -5 1 1 0 230 1 1.1 0.9;\n\
        2 1 0 0 0 30 1 1 0 230 1 1.1 0.9;\n\
        3 1 0 0 0 0 1 1 0 230 1 1.1 0.9;\n];\n\
        mpc.branch = [\n\
        1 2 0.01 0.1 0.04 0 0 0 1.05 -3 1 -360 360;\n\
        2 3 0.02 0.2 0 0 0 0 0 0 0 -360 360;\n];\n";
    let case = parse_case(text, "tap.m").unwrap();
    let y = admittance(&case, false);
    let ys = Complex::new(1.0, 0.0) / Complex::new(0.01, 0.1);
    let t = Complex::from_polar(1.05, (-3.0f64).to_radians());
    let ytt = ys + Complex::new(0.0, 0.02);
    let want = [
        [
            ytt / (1.05 * 1.05) + Complex::new(0.1, -0.05),
            -ys / t.conj(),
            Complex::ZERO,
        ],
        [-ys / t, ytt + Complex::new(0.0, 0.3), Complex::ZERO],
        [Complex::ZERO; 3],
    ];
    for i in 0..3 {
        for k in 0..3 {
            assert!(
                (y[(i, k)] - want[i][k]).norm() < 1e-12,
                "({i},{k}) {}",
                y[(i, k)]
            );
        }
    }
    let yl = admittance(&case, true);
    assert!((yl[(0, 0)] - y[(0, 0)] - Complex::new(0.5, -0.2)).norm() < 1e-15);
    // Bus 3 hangs on an out-of-service branch: an island when not kept.
    let e = reduce_case(&case, &[1, 2], false).unwrap_err();
    assert_eq!(
        e,
        MatpowerError::Island {
            indices: vec![2],
            ids: vec![3]
        }
    );
    assert!(e.to_string().contains("bus 3"), "{e}");
    // With a phase shifter Y is not symmetric and is not symmetrized.
    let red = reduce_case(&case, &[1, 2, 3], false).unwrap();
    assert!((red.y()[(0, 1)] - want[0][1]).norm() < 1e-12);
    assert!((red.y()[(1, 0)] - want[1][0]).norm() < 1e-12);
}

#[test]
fn parser_syntax_variants() {
    let text = "% header\n\
        function mpc = odd\n\
        mpc.version = '2';\n\
        %{\nmpc.baseMVA = 7;\n%}\n\
        mpc.baseMVA = 1e2 ; % base\n\
        mpc.bus_name = { 'a%b'; 'it''s [' };\n\
        mpc.gen = [ 1 0 0 Inf -Inf 1 100 1 ...\n   300 10 ];\n\
        mpc.bus = [ 1, 3, 0.0, 0, 0, 0, 1, 1.0, 0, 4.16, 1, 1.1, .9 ; 2 1 +1.5E+001 \
        -2.5e-1 0 0 1 1 0 4.16 1 1.1 0.9 % comment\n];\n\
        mpc.branch = [1 2 0.01 ...  continued\n  0.02 0 0 0 0 0 0 1 -360 360]; mpc.x = [1 2];\n\
        mpc.gencost = [\n 2 0 0 3 0.01 40 0;\n];\nend\n";
    let case = parse_case(text, "odd.m").unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(case.base_mva, 100.0);
    assert_eq!(case.buses.len(), 2);
    assert_eq!(case.buses[1].pd, 15.0);
    assert_eq!(case.buses[1].qd, -0.25);
    assert_eq!(case.buses[0].vmin, 0.9);
    assert_eq!(case.branches.len(), 1);
    assert_eq!(case.branches[0].x, 0.02);
    // An extra column on every row (e.g. OPF results) is fine; CRLF line ends too.
    let text = case_text(
        "1 3 0 0 0 0 1 1 0 4.16 1 1.1 0.9 5.5;\r\n2 1 0 0 0 0 1 1 0 4.16 1 1.1 0.9 6;\r\n",
        "1 2 0.1 0.2 0 0 0 0 0 0 1 -360 360 1 2 3 4;\r\n",
    );
    assert_eq!(parse_case(&text, "x.m").unwrap().buses.len(), 2);
}

/// (e) Malformed cases: the message names the file, the line and the problem.
#[test]
fn malformed_cases_name_the_line() {
    let good_bus = bus_row(1) + &bus_row(2);
    let good_branch = line_row(1, 2, 0.1, 0.2);
    // Lines: 1 function, 2 version, 3 baseMVA, 4 "mpc.bus = [", 5.. bus rows.
    let cases: Vec<(String, &str)> = vec![
        (
            case_text(&good_bus, &good_branch).replace("mpc.baseMVA = 1;\n", ""),
            "bad.m:9: no mpc.baseMVA",
        ),
        (
            case_text(&good_bus, "1 2 0.1 0.2 0 0 0 0 0 0;\n"),
            "bad.m:9: mpc.branch row has 10 columns",
        ),
        (
            case_text(
                &good_bus,
                &(good_branch.clone() + &line_row(2, 7, 0.1, 0.2)),
            ),
            "bad.m:10: branch 2 -> 7 names bus 7, which is not in mpc.bus",
        ),
        (
            case_text(
                &(good_bus.clone() + "3 1 0 0 0 0 1 1 0 4.16 1 1.1;\n"),
                &good_branch,
            ),
            "bad.m:7: mpc.bus: row has 12 columns, but the first row (line 5) has 13",
        ),
        (
            case_text("3 1 0 0 0 0 1 1 0 4.16 1 1.1;\n", &good_branch),
            "bad.m:5: mpc.bus row has 12 columns",
        ),
        (
            case_text(&(good_bus.clone() + &bus_row(1)), &good_branch),
            "bad.m:7: bus 1 is defined again (first at line 5)",
        ),
        (
            case_text(&good_bus.replace("4.16", "4.1x6"), &good_branch),
            "bad.m:5: mpc.bus: cannot read '4.1x6' as a number",
        ),
        (
            case_text(&good_bus, &line_row(1, 2, 0.0, 0.0)),
            "bad.m:9: branch 1 -> 2: zero impedance",
        ),
        (
            case_text(&good_bus, &line_row(2, 2, 0.1, 0.1)),
            "bad.m:9: branch 2 -> 2: connects bus 2 to itself",
        ),
        (
            case_text(&good_bus.replace("2 1 0", "2.5 1 0"), &good_branch),
            "bad.m:6: bus_i = 2.5 is not a positive integer",
        ),
        (
            case_text(&good_bus, &good_branch)
                .strip_suffix("];\n")
                .unwrap_or_default()
                .to_string(),
            "bad.m:8: mpc.branch: the '[' opened here is never closed",
        ),
        (
            case_text(&good_bus, &good_branch).replacen("];\n", "\n", 1),
            "bad.m:8: mpc.bus: cannot read 'mpc.branch' as a number",
        ),
        (
            case_text(&good_bus, &good_branch).replace("mpc.baseMVA = 1", "mpc.baseMVA = 0"),
            "bad.m:3: mpc.baseMVA = 0 must be finite and > 0",
        ),
        (
            case_text(&good_bus, &good_branch) + "mpc.bus(:, 3) = 0;\n",
            "bad.m:11: indexed assignment to mpc.bus",
        ),
        (
            case_text(&good_bus, &good_branch) + "mpc.bus = [];\n",
            "bad.m:11: mpc.bus is assigned again (first at line 4)",
        ),
        (
            case_text(&good_bus, &good_branch).replace("mpc.version = '2'", "x = 'oops"),
            "bad.m:2: unterminated string",
        ),
    ];
    for (text, want) in &cases {
        let err = parse_case(text, "bad.m").expect_err(want).to_string();
        assert!(err.starts_with(want), "got  {err}\nwant {want}...\n{text}");
    }
    // PCC errors (no file line: the PCC list comes from the caller).
    let case = parse_case(&case_text(&good_bus, &good_branch), "ok.m").unwrap();
    let pcc_cases: [(&[u32], &str); 3] = [
        (&[1, 99], "PCC bus 99 is not a bus of the case"),
        (&[2, 2], "PCC bus 2 is listed more than once"),
        (&[], "Kron reduction: no bus to keep"),
    ];
    for (pcc, want) in pcc_cases {
        let err = reduce_case(&case, pcc, false).unwrap_err().to_string();
        assert_eq!(err, want);
    }
}

#[test]
fn kron_errors() {
    let z = Complex::ZERO;
    let one = Complex::new(1.0, -2.0);
    // 0 - 1 connected, 2 - 3 a separate island of pure series lines.
    let y = DMatrix::from_row_slice(
        4,
        4,
        &[
            one, -one, z, z, -one, one, z, z, z, z, one, -one, z, z, -one, one,
        ],
    );
    assert!(matches!(
        kron_reduce(&y, &[0]),
        Err(MatpowerError::Island { ref indices, .. }) if indices == &vec![2, 3]
    ));
    assert!(kron_reduce(&y, &[0, 2]).is_ok());
    assert!(matches!(
        kron_reduce(&y, &[0, 0]),
        Err(MatpowerError::InvalidKeep(_))
    ));
    assert!(matches!(
        kron_reduce(&y, &[4]),
        Err(MatpowerError::InvalidKeep(_))
    ));
    assert!(matches!(
        kron_reduce(&DMatrix::zeros(2, 3), &[0]),
        Err(MatpowerError::InvalidKeep(_))
    ));
    let mut y_nan = y.clone();
    y_nan[(0, 0)] = Complex::new(f64::NAN, 0.0);
    assert!(matches!(
        kron_reduce(&y_nan, &[0, 2]),
        Err(MatpowerError::InvalidKeep(_))
    ));
    // Connected but singular: bus 2 has zero self-admittance (a lone mutual term).
    let a = Complex::new(0.0, 1.0);
    let y = DMatrix::from_row_slice(3, 3, &[one, -one, z, -one, one, z, z, z, z]);
    let mut y2 = y.clone();
    y2[(1, 2)] = a;
    y2[(2, 1)] = a;
    assert!(matches!(
        kron_reduce(&y2, &[0, 1]),
        Err(MatpowerError::Singular { index: 2, .. })
    ));
    // Singular only to round-off: bus 1's tie to the kept bus 0 is cancelled by a
    // negative shunt, leaving the floating line 1-2 (pivot ~ ε|y|, not exactly zero).
    let (a, yl) = (
        Complex::new(0.1, 0.3),
        Complex::new(1.0, 0.0) / Complex::new(0.07, 0.13),
    );
    let y3 = DMatrix::from_row_slice(3, 3, &[a, -a, z, -a, a + yl - a, -yl, z, -yl, yl]);
    assert!(matches!(
        kron_reduce(&y3, &[0]),
        Err(MatpowerError::Singular { .. })
    ));
    // Keeping everything returns the (permuted) matrix itself.
    let red = kron_reduce(&y, &[2, 1, 0]).unwrap();
    assert_eq!(red[(2, 2)], y[(0, 0)]);
    assert_eq!(red[(1, 2)], y[(1, 0)]);
}

#[test]
fn ieee_names() {
    assert_eq!(ieee123_default_pcc(), [56, 47, 5, 17, 37]);
    let names = ["150", "35", "52", "67", "101"];
    let merged = ["149", "135", "152", "160", "197"];
    for (k, mp) in ieee123_default_pcc().into_iter().enumerate() {
        assert_eq!(ieee_name_to_bus(names[k]), Some(mp));
        assert_eq!(ieee_name_to_bus(merged[k]), Some(mp));
        assert_eq!(bus_to_ieee_name(mp), Some(names[k]));
    }
    // The table is a bijection onto the 56 buses of the case.
    let case = case_from_file();
    let mut seen = std::collections::HashSet::new();
    for bus in &case.buses {
        let name = bus_to_ieee_name(bus.id).expect("every bus named");
        assert_eq!(ieee_name_to_bus(name), Some(bus.id));
        assert!(seen.insert(name));
    }
    assert_eq!(ieee_name_to_bus("114"), None);
    assert_eq!(parse_bus_ref("56").unwrap(), 56);
    assert_eq!(parse_bus_ref("ieee:150").unwrap(), 56);
    assert_eq!(parse_bus_ref(" ieee:135 ").unwrap(), 47);
    for bad in ["ieee:114", "0", "-3", "x", "ieee:", ""] {
        assert!(
            matches!(parse_bus_ref(bad), Err(MatpowerError::BadBusRef(_))),
            "{bad}"
        );
    }
    // Same reduction whichever way the PCCs are named.
    let by_name: Vec<u32> = names
        .iter()
        .map(|n| parse_bus_ref(&format!("ieee:{n}")).unwrap())
        .collect();
    assert_eq!(by_name, ieee123_default_pcc());
}

/// Never panic: every prefix of the real case, and single-character corruptions of it.
#[test]
fn parse_never_panics() {
    let text = IEEE123_CASE_M;
    for end in (0..=text.len()).step_by(3) {
        let _ = parse_case(&text[..end], "prefix.m");
    }
    let bytes = text.as_bytes();
    const ALPHABET: &[u8] = b"[];,'%.= \n0-eE{}(\"x";
    let mut state = 0x2545F4914F6CDD1Du64;
    for _ in 0..2000 {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let pos = (state % bytes.len() as u64) as usize;
        let repl = ALPHABET[(state >> 40) as usize % ALPHABET.len()];
        let mut b = bytes.to_vec();
        b[pos] = repl;
        let s = String::from_utf8(b).expect("ascii");
        if let Ok(case) = parse_case(&s, "mutant.m") {
            let _ = reduce_case(&case, &ieee123_default_pcc(), false);
        }
    }
}
