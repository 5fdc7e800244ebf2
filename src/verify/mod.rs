//! Verification cases: each computes quantities with known references and says how far off they
//! are, against a tolerance whose origin is stated.

mod lubrication;
mod poiseuille;
mod rigid_arrays;
mod rigid_cylinder;
mod shear_layer;
mod soft_channel;
mod soft_cylinder;
mod stability;

use crate::error::{Error, Result};
use crate::petsc::Session;

/// One verified quantity.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Check {
    pub case: String,
    pub quantity: String,
    pub value: f64,
    pub reference: f64,
    /// Where the reference comes from.
    pub reference_source: String,
    pub rel_error: f64,
    pub tolerance: f64,
    /// Why this tolerance.
    pub tolerance_reason: String,
    pub cells: String,
    pub wall_seconds: f64,
    pub pass: bool,
    /// "relative": pass when rel_error <= tolerance; "at least": pass when value >= reference;
    /// "report": a measured figure set beside a model's value, not judged (always passes).
    pub comparison: &'static str,
}

/// |value - reference| / |reference|, or |value| for a zero reference.
fn relative_error(value: f64, reference: f64) -> f64 {
    if reference != 0.0 {
        (value - reference).abs() / reference.abs()
    } else {
        value.abs()
    }
}

/// A verification scene from its text and `--set` overrides; a bad one is a usage error.
fn parse_scene<S: AsRef<str>>(text: &str, sets: &[S]) -> Result<crate::scene::Scene> {
    let sets: Vec<String> = sets.iter().map(|s| s.as_ref().to_string()).collect();
    crate::scene::parse(text, None, &sets)
        .map(|l| l.scene)
        .map_err(|e| Error::Usage(e.to_string()))
}

impl Check {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        case: &str,
        quantity: String,
        value: f64,
        reference: f64,
        source: &str,
        tolerance: f64,
        why: &str,
        cells: String,
        wall: f64,
    ) -> Self {
        let rel_error = relative_error(value, reference);
        Check {
            case: case.into(),
            quantity,
            value,
            reference,
            reference_source: source.into(),
            rel_error,
            tolerance,
            tolerance_reason: why.into(),
            cells,
            wall_seconds: wall,
            pass: rel_error <= tolerance,
            comparison: "relative",
        }
    }

    /// A check that `value` is at least `bound` (an order of convergence, a ratio that must rise).
    #[allow(clippy::too_many_arguments)]
    pub fn at_least(
        case: &str,
        quantity: String,
        value: f64,
        bound: f64,
        source: &str,
        why: &str,
        cells: String,
        wall: f64,
    ) -> Self {
        Check {
            case: case.into(),
            quantity,
            value,
            reference: bound,
            reference_source: source.into(),
            rel_error: ((bound - value) / bound.abs().max(f64::MIN_POSITIVE)).max(0.0),
            tolerance: 0.0,
            tolerance_reason: why.into(),
            cells,
            wall_seconds: wall,
            pass: value >= bound,
            comparison: "at least",
        }
    }

    /// A figure reported beside a model's value (`reference`) and not judged: the model is not a
    /// reference solution for the case (a fitted constant, how well a law's shape fits).
    pub fn report(
        case: &str,
        quantity: String,
        value: f64,
        reference: f64,
        source: &str,
        cells: String,
        wall: f64,
    ) -> Self {
        Check {
            case: case.into(),
            quantity,
            value,
            reference,
            reference_source: source.into(),
            rel_error: relative_error(value, reference),
            tolerance: f64::INFINITY,
            tolerance_reason: "reported, not judged".into(),
            cells,
            wall_seconds: wall,
            pass: true,
            comparison: "report",
        }
    }
}

/// How thorough a case is: `Fast` for `cargo test`, `Full` for `softbed verify`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    Fast,
    Full,
}

pub struct Case {
    pub name: &'static str,
    pub about: &'static str,
    run: fn(&Session, Level) -> Result<Vec<Check>>,
}

pub const CASES: &[Case] = &[
    Case {
        name: "poiseuille",
        about: "plane channel between walls: exact discrete flux Q(1 + 2/N^2) and second-order convergence to Q",
        run: poiseuille::run,
    },
    Case {
        name: "lubrication",
        about: "rigid channel of slowly varying width: the flux against the lubrication integral, error O((h0/lambda)^2)",
        run: lubrication::run,
    },
    Case {
        name: "rigid-cylinder",
        about: "rigid cylinder in a periodic cell: every shipped options file gives the direct solver's permeability",
        run: rigid_cylinder::run,
    },
    Case {
        name: "rigid-arrays",
        about: "square and hexagonal arrays of rigid cylinders, c = 0.1 to 0.6: permeability against Sangani & Acrivos, Drummond & Tahir and Gebart",
        run: rigid_arrays::run,
    },
    Case {
        name: "soft-cylinder",
        about: "anchored neo-Hookean cylinder: true steady states at beta = 0.5, 1, 2, the steady flux's convergence in dx, the transient's in dt, flux rising with beta",
        run: soft_cylinder::run,
    },
    Case {
        name: "soft-channel",
        about: "throat between two wall-anchored soft half-cylinders, beta = 0.01 to 3: rigid limit, flux rising with beta, and the Winkler law's fitted stiffness and shape",
        run: soft_channel::run,
    },
    Case {
        name: "shear-layer",
        about: "neo-Hookean layer bonded to a wall at wall strains 1, 5, 20: steady q and B against the exact large-strain solution, second order in dx",
        run: shear_layer::run,
    },
    Case {
        name: "stability",
        about: "hard soft cases (beta = 100 bed, dt = 10 mu/G, near contact, inertia, a failing solve): each ends steady, at its time limit with SPD B, or with a named stop",
        run: stability::run,
    },
];

/// Runs the named cases (all when `names` is empty).
/// Refuses a name that is not a verification case, naming the cases.
pub fn check_names(names: &[String]) -> Result<()> {
    for n in names {
        if !CASES.iter().any(|c| c.name == n) {
            let known: Vec<&str> = CASES.iter().map(|c| c.name).collect();
            return Err(Error::Usage(format!(
                "unknown verification case `{n}`; cases are: {}",
                known.join(", ")
            )));
        }
    }
    Ok(())
}

pub fn run(session: &Session, names: &[String], level: Level) -> Result<Vec<Check>> {
    check_names(names)?;
    let mut out = Vec::new();
    for case in CASES
        .iter()
        .filter(|c| names.is_empty() || names.iter().any(|n| n == c.name))
    {
        out.extend((case.run)(session, level)?);
    }
    Ok(out)
}

/// The checks as Markdown (docs/validation.md): the build and the machine at the head, then per
/// case a table of its checks and the references and tolerances they rest on.
pub fn report(checks: &[Check], level: Level, command: &str) -> String {
    let mut out = format!(
        "# Validation\n\nWritten by `{command}`: softbed {}, on {} ({} level). Each check's \
         reference and the reason for its tolerance follow its case's table.\n",
        crate::version(),
        crate::bench::machine(),
        match level {
            Level::Fast => "fast",
            Level::Full => "full",
        }
    );
    let failed = checks.iter().filter(|c| !c.pass).count();
    let reported = checks.iter().filter(|c| c.comparison == "report").count();
    out.push_str(&format!(
        "\n{} passed, {failed} failed, {reported} reported.\n",
        checks.len() - failed - reported
    ));
    let mut cases: Vec<&str> = checks.iter().map(|c| c.case.as_str()).collect();
    cases.dedup();
    for case in cases {
        out.push_str(&format!(
            "\n## {case}\n\n| check | value | reference | error | tolerance | result | grid | s |\n|---|---:|---:|---:|---:|---|---|---:|\n"
        ));
        let mine: Vec<&Check> = checks.iter().filter(|c| c.case == case).collect();
        for c in &mine {
            let (error, tolerance, result) = match c.comparison {
                "report" => ("".to_string(), "reported".to_string(), "info"),
                "at least" => (
                    "".to_string(),
                    format!(">= {:.4e}", c.reference),
                    if c.pass { "pass" } else { "FAIL" },
                ),
                _ => (
                    format!("{:.2e}", c.rel_error),
                    format!("{:.2e}", c.tolerance),
                    if c.pass { "pass" } else { "FAIL" },
                ),
            };
            out.push_str(&format!(
                "| {} | {:.6e} | {:.6e} | {error} | {tolerance} | {result} | {} | {:.1} |\n",
                c.quantity.replace('|', "\\|"),
                c.value,
                c.reference,
                c.cells,
                c.wall_seconds
            ));
        }
        let mut grounds: Vec<(&str, &str)> = mine
            .iter()
            .map(|c| (c.reference_source.as_str(), c.tolerance_reason.as_str()))
            .collect();
        grounds.dedup();
        out.push('\n');
        for (source, reason) in grounds {
            out.push_str(&format!("- reference: {source}; tolerance: {reason}\n"));
        }
    }
    out
}
