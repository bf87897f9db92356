//! `netlyap`: the command-line tool. See README.md for the quickstart.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use netlyap::methods::MethodArgs;
use netlyap::tools::cli;

#[derive(Parser)]
#[command(
    name = "netlyap",
    version,
    about = "Certified stability of networks of nonlinear subsystems"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Write a built-in case study as a problem file (mg3, mg4, ieee123).
    Case {
        /// mg3 | mg4 | ieee123
        name: String,
        /// Output file (default: stdout).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// Write a generated problem file (a recipe for regular networks).
    Generate {
        #[command(subcommand)]
        what: GenerateCmd,
    },
    /// Import a network.
    Import {
        #[command(subcommand)]
        what: ImportCmd,
    },
    /// Parse and validate a problem file; print its nodes, terms and derived set points.
    Info {
        /// The problem file.
        problem: PathBuf,
    },
    /// The linearisation at the origin: its spectral abscissa and verdict (locally
    /// exponentially stable or not); with --matrices also M = dc/dy(0), A = dF/dx(0) and
    /// the eigenvalues.
    Linearize {
        /// The problem file.
        problem: PathBuf,
        /// Also print M, A and every eigenvalue.
        #[arg(long)]
        matrices: bool,
    },
    /// Certify a problem: synthesis, interval proofs, exact LMI; writes a certificate.
    Certify {
        /// The problem file.
        problem: PathBuf,
        /// Method: quadratic (one SDP), dnl (neural storage functions, ADMM), dncl (dnl
        /// with secondary gains), or a central baseline: ql, qcl (one quadratic V of the
        /// whole network, without / with an LQR gain), cnl, cncl (one neural V, trained
        /// centrally, without / with a trained gain).
        #[arg(long, default_value = "quadratic")]
        method: String,
        /// Storage-function form: quadratic, or neural (implied by --method dnl|dncl).
        #[arg(long)]
        storage: Option<String>,
        /// dnl/dncl: hidden width of the storage networks.
        #[arg(long, default_value_t = 6)]
        hidden: usize,
        /// dnl/dncl: output width of the storage networks.
        #[arg(long, default_value_t = 3)]
        outputs: usize,
        /// dnl/dncl: samples per (C2) piece (default: 2000, or 4000 with more than 8 states,
        /// as in the paper).
        #[arg(long)]
        samples: Option<usize>,
        /// dnl/dncl: Adam epochs per retraining.
        #[arg(long, default_value_t = 300)]
        epochs: usize,
        /// dnl/dncl: ADMM iteration budget per box scale.
        #[arg(long, default_value_t = 8)]
        admm_iters: usize,
        /// dnl/dncl: start the network part of every V_i flat inside the domain and steep at
        /// its faces, at K times the quadratic part there (0: a small random network). Default:
        /// K = 0.3 where the quadratic warm start certifies the whole domain in exact mode,
        /// else 0.
        #[arg(long, value_name = "K")]
        shape: Option<f64>,
        /// quadratic, dnl, dncl: attempts of the level search after the box search (default:
        /// 8 for quadratic, 10 for dnl/dncl; 0: certify the box search's region only). A
        /// bound for large networks, where every attempt is a network-wide synthesis.
        #[arg(long)]
        level_steps: Option<usize>,
        /// quadratic: the box scale the box search starts at, in (0, 1] (default 1, the whole
        /// domain; the float's exact binary value). It halves from there until an attempt
        /// proves, and bisects upwards only towards a scale that failed: a start that proves
        /// is the run's one attempt. A bound for large networks, where every attempt is a
        /// network-wide synthesis.
        #[arg(long)]
        scale_start: Option<f64>,
        /// Interconnection mode: exact (the true network), linearized (the paper's model) or bounded.
        #[arg(long, default_value = "exact")]
        mode: String,
        /// Seed of every random choice.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output certificate (default: next to the problem, METHOD[-MODE].cert.json).
        #[arg(short, long)]
        output: Option<PathBuf>,
        /// End the run after this many seconds: no certificate, a report of what was proved
        /// so far, exit code 3.
        #[arg(long)]
        time_limit: Option<f64>,
        /// No progress (neither bars on a terminal nor lines in a log); the summary stays.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Benchmark: certify built-in cases in the given modes, replay with the checker, and
    /// write a Markdown table of the measured figures.
    Bench {
        /// Cases (comma-separated): mg3, mg4, ieee123, or a generated feeder
        /// feederN[-radial|-meshed][-sSEED][-lines|-bus] (`netlyap generate feeder`; radial,
        /// seed 1, bus form).
        #[arg(long, value_delimiter = ',', default_value = "mg3,mg4,ieee123")]
        cases: Vec<String>,
        /// Modes (comma-separated).
        #[arg(long, value_delimiter = ',', default_value = "exact")]
        modes: Vec<String>,
        /// Methods (comma-separated): quadratic, dnl, dncl, ql, qcl, cnl, cncl.
        #[arg(long, value_delimiter = ',', default_value = "quadratic")]
        methods: Vec<String>,
        /// Estimate each closed loop's basin from this many uniform samples of the domain
        /// (simulation, as `netlyap basin`) and report each region's share of it (0: skip).
        #[arg(long, default_value_t = 0)]
        basin: usize,
        /// End each run after this many seconds (reported as not proved).
        #[arg(long, allow_hyphen_values = true)]
        time_limit: Option<f64>,
        /// quadratic, dnl, dncl: level-search attempts (as `certify --level-steps`).
        #[arg(long)]
        level_steps: Option<usize>,
        /// Output file (default: stdout).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// The paper's comparison for one case: every method in both models certified afresh,
    /// checked, compared with the committed certificates, drawn on the paper's planes;
    /// writes docs/results/CASE.md and its figures.
    Report {
        /// The case: mg3, mg4 or ieee123.
        case: String,
        /// Methods (comma-separated).
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "dncl,dnl,quadratic,cncl,cnl,qcl,ql"
        )]
        methods: Vec<String>,
        /// Budget of each certify run, seconds.
        #[arg(long, default_value_t = 120.0, allow_hyphen_values = true)]
        time_limit: f64,
        /// Uniform samples of the domain for each closed loop's basin estimate.
        #[arg(long, default_value_t = 1000)]
        basin: usize,
        /// Grid points per axis of the figures.
        #[arg(long, default_value_t = 61)]
        grid: usize,
        /// The committed certificates (default: certificates/CASE).
        #[arg(long)]
        certs: Option<PathBuf>,
        /// Output directory (default: docs/results).
        #[arg(long)]
        out_dir: Option<PathBuf>,
    },
    /// Figure of certified regions: projection on two states (others 0), SVG and PNG.
    Region {
        /// The problem file.
        problem: PathBuf,
        /// Certificates (the first is filled, all are outlined).
        #[arg(required = true)]
        certs: Vec<PathBuf>,
        /// State on the horizontal axis.
        #[arg(long)]
        x: String,
        /// State on the vertical axis.
        #[arg(long)]
        y: String,
        /// Grid points per axis.
        #[arg(long, default_value_t = 200)]
        grid: usize,
        /// Output stem (writes STEM.svg and STEM.png).
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Estimate the true basin of attraction inside the domain by simulation, and how much
    /// of it each certificate covers.
    Basin {
        /// The problem file.
        problem: PathBuf,
        /// Certificates to measure (repeatable).
        #[arg(long = "cert")]
        certs: Vec<PathBuf>,
        /// Uniform samples of the domain.
        #[arg(long, default_value_t = 3000)]
        samples: usize,
        /// Points sampled inside each certified region.
        #[arg(long, default_value_t = 200)]
        inside: usize,
        /// Seed of the samples.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// Simulate the true nonlinear network (adaptive Dopri5) and write CSV.
    Simulate {
        /// The problem file.
        problem: PathBuf,
        /// Initial state, comma-separated, stacked in node order.
        #[arg(long, allow_hyphen_values = true)]
        x0: String,
        /// End time.
        #[arg(long)]
        t_end: f64,
        /// Secondary gain of a node: NODE=K11,K12;K21,K22 (rows separated by `;`). Repeatable.
        #[arg(long)]
        gain: Vec<String>,
        /// Take the gains from a certificate instead.
        #[arg(long)]
        gains_from: Option<PathBuf>,
        /// Output CSV (default: stdout).
        #[arg(short, long)]
        output: Option<PathBuf>,
        /// Also plot the trajectories to STEM.svg and STEM.png.
        #[arg(long)]
        plot: Option<PathBuf>,
        /// Output sampling interval.
        #[arg(long, default_value_t = 0.01)]
        dt: f64,
    },
}

#[derive(Subcommand)]
enum GenerateCmd {
    /// A ring of N coupled reversed Van der Pol oscillators.
    Vdp {
        /// Number of oscillators (≥ 2).
        #[arg(long)]
        nodes: usize,
        /// μ (exact decimal).
        #[arg(long, default_value = "1")]
        mu: String,
        /// The coupling gain m of m·x_i1·x_(i+1)2 (exact decimal).
        #[arg(long, default_value = "0.1")]
        coupling: String,
        /// Output file (default: stdout).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// N subsystems on a synthetic network, reproducible from a seed: droop-controlled
    /// microgrids on a feeder (case III's parameter ranges, IEEE 123 line segments), or a
    /// ring of reversed Van der Pol oscillators.
    Feeder {
        /// Number of subsystems (≥ 2).
        #[arg(long)]
        nodes: usize,
        /// Seed of the parameter and line draws (droop kind).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// radial (a tree) or meshed (the tree plus tie lines); droop kind only.
        #[arg(long)]
        topology: Option<String>,
        /// droop (microgrids) or vdp (a ring of Van der Pol oscillators, μ = 1, m = 0.1).
        #[arg(long, default_value = "droop")]
        kind: String,
        /// How the injections are written as coupling terms (droop kind): bus (the default:
        /// an own term per node and one term per neighbour, the form of the scaling figures
        /// in docs/benchmarks.md) or lines (line flows, as `import matpower` writes; the same
        /// dynamics, and larger regions in exact mode, docs/design.md §7.1).
        #[arg(long, value_parser = ["bus", "lines"])]
        form: Option<String>,
        /// Output file (default: stdout).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
}

#[derive(Subcommand)]
enum ImportCmd {
    /// A MATPOWER case, Kron-reduced to the given coupling (PCC) buses, with droop control.
    Matpower {
        /// The MATPOWER case file (.m).
        case: PathBuf,
        /// The PCC buses, one per microgrid: MATPOWER bus numbers (e.g. 56) or IEEE names (ieee:150).
        #[arg(long, num_args = 1.., required = true)]
        pcc: Vec<String>,
        /// Model loads as constant-impedance shunts at 1 p.u.
        #[arg(long)]
        load_shunts: bool,
        /// How the injections are written as coupling terms: lines (line flows, each
        /// vanishing when both ends move together; the shunt part in the first line's term)
        /// or bus (an own term E_i²G_ii per node and one term per neighbour). The same
        /// dynamics; exact mode certifies larger regions in line form (case III: 44 times the
        /// volume, docs/design.md §7.1).
        #[arg(long, default_value = "lines", value_parser = ["lines", "bus"])]
        form: String,
        /// Droop parameters ([[mg]] tables with J_delta, J_E, D_delta, D_E, delta_deg, E).
        #[arg(long)]
        droop: Option<PathBuf>,
        /// The problem name.
        #[arg(long, default_value = "imported")]
        name: String,
        /// Domain half-widths for angle and voltage deviations.
        #[arg(long, default_value = "1")]
        angle_box: String,
        /// Domain half-width for voltage deviations.
        #[arg(long, default_value = "0.5")]
        voltage_box: String,
        /// Output problem file (default: stdout).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Under `mpirun` (feature `mpi`), only `certify` is distributed; MPI stays initialised
    // until the end of main.
    let session = match netlyap::dist::init() {
        Ok(s) => s,
        Err(e) => {
            eprintln!("netlyap: {e}");
            return ExitCode::from(2);
        }
    };
    if netlyap::dist::rank_size().1 > 1 && !matches!(cli.cmd, Cmd::Certify { .. }) {
        if netlyap::dist::is_root() {
            eprintln!("netlyap: under mpirun only `certify` is distributed; run other commands without mpirun");
        }
        return ExitCode::from(2);
    }
    let r = match cli.cmd {
        Cmd::Case { name, output } => cli::case(&name, output.as_deref()),
        Cmd::Generate {
            what:
                GenerateCmd::Vdp {
                    nodes,
                    mu,
                    coupling,
                    output,
                },
        } => netlyap::model::generate::vdp_ring(nodes, &mu, &coupling)
            .map_err(cli::CliError::input)
            .and_then(|t| cli::emit(output.as_deref(), &t)),
        Cmd::Generate {
            what:
                GenerateCmd::Feeder {
                    nodes,
                    seed,
                    topology,
                    kind,
                    form,
                    output,
                },
        } => cli::generate_feeder(nodes, seed, topology.as_deref(), &kind, form.as_deref())
            .map_err(cli::CliError::input)
            .and_then(|t| cli::emit(output.as_deref(), &t)),
        Cmd::Import {
            what:
                ImportCmd::Matpower {
                    case,
                    pcc,
                    load_shunts,
                    form,
                    droop,
                    name,
                    angle_box,
                    voltage_box,
                    output,
                },
        } => cli::import_matpower(
            &case,
            &pcc,
            &netlyap::model::cases::ImportOptions {
                load_shunts,
                form: if form == "bus" {
                    netlyap::model::cases::Form::Bus
                } else {
                    netlyap::model::cases::Form::Lines
                },
                boxes: (angle_box, voltage_box),
            },
            droop.as_deref(),
            &name,
            output.as_deref(),
        ),
        Cmd::Info { problem } => cli::info(&problem),
        Cmd::Basin {
            problem,
            certs,
            samples,
            inside,
            seed,
        } => netlyap::tools::basin::command(
            &problem,
            &certs,
            &netlyap::tools::basin::BasinOptions {
                samples,
                inside,
                seed,
            },
        ),
        Cmd::Region {
            problem,
            certs,
            x,
            y,
            grid,
            output,
        } => netlyap::tools::region::region(&problem, &certs, &x, &y, grid, &output),
        Cmd::Bench {
            cases,
            modes,
            methods,
            basin,
            time_limit,
            level_steps,
            output,
        } => netlyap::tools::bench::bench(
            &cases,
            &modes,
            &methods,
            basin,
            time_limit,
            &MethodArgs {
                level_steps,
                ..MethodArgs::default()
            },
            output.as_deref(),
        ),
        Cmd::Report {
            case,
            methods,
            time_limit,
            basin,
            grid,
            certs,
            out_dir,
        } => netlyap::tools::report::report(
            &case,
            &netlyap::tools::report::ReportOptions {
                methods,
                time_limit,
                basin_samples: basin,
                grid,
                cert_dir: certs.unwrap_or_else(|| PathBuf::from("certificates").join(&case)),
                out_dir: out_dir.unwrap_or_else(|| PathBuf::from("docs/results")),
            },
        ),
        Cmd::Certify {
            problem,
            method,
            storage,
            mode,
            seed,
            output,
            hidden,
            outputs,
            samples,
            epochs,
            admm_iters,
            shape,
            level_steps,
            scale_start,
            time_limit,
            quiet,
        } => cli::certify(
            &problem,
            &cli::CertifyArgs {
                method,
                storage,
                mode,
                seed,
                hidden,
                outputs,
                samples,
                epochs,
                admm_iters,
                shape,
                level_steps,
                scale_start,
                time_limit,
                quiet,
            },
            output.as_deref(),
        ),
        Cmd::Linearize { problem, matrices } => cli::linearize(&problem, matrices),
        Cmd::Simulate {
            problem,
            x0,
            t_end,
            gain,
            gains_from,
            output,
            plot,
            dt,
        } => cli::simulate(
            &problem,
            &x0,
            t_end,
            &gain,
            gains_from.as_deref(),
            output.as_deref(),
            plot.as_deref(),
            dt,
        ),
    };
    let code = match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One `netlyap: ` prefix per line: a file with several errors reports each
            // (every rank has the same error: rank 0 prints it).
            if netlyap::dist::is_root() {
                for line in e.message.lines() {
                    eprintln!("netlyap: {line}");
                }
            }
            ExitCode::from(e.code)
        }
    };
    drop(session);
    code
}
