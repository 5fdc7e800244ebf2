//! Scenes: TOML files (unknown keys rejected) with `--set KEY=VALUE` overrides, validated before any
//! compute starts. Every key has a documented default, so a scene says only what differs.

mod overrides;

pub use overrides::apply_override;

use crate::geometry::{Cylinder, Layer};
use crate::grid::{MacGrid, YBoundary};
pub use crate::physics::refmap::MapSharing;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

/// The built-in default scene, run by `softbed run` without a scene file.
pub const DEFAULT_SCENE: &str = include_str!("../../configs/quick.toml");

/// The options files shipped in `configs/`, compiled in so a scene can name them from anywhere.
pub const SHIPPED_OPTIONS: &[(&str, &str)] = &[
    (
        "schur_hypre.opts",
        include_str!("../../configs/schur_hypre.opts"),
    ),
    (
        "schur_hypre_bcgs.opts",
        include_str!("../../configs/schur_hypre_bcgs.opts"),
    ),
    (
        "schur_darcy_bcgs.opts",
        include_str!("../../configs/schur_darcy_bcgs.opts"),
    ),
    ("lu.opts", include_str!("../../configs/lu.opts")),
    ("simple.opts", include_str!("../../configs/simple.opts")),
    (
        "minres_blockdiag.opts",
        include_str!("../../configs/minres_blockdiag.opts"),
    ),
    (
        "bed_schur.opts",
        include_str!("../../configs/bed_schur.opts"),
    ),
];

#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Scene {
    pub domain: Domain,
    pub fluid: Fluid,
    pub drive: Drive,
    pub solid: Solid,
    pub cylinders: Vec<Cylinder>,
    /// Soft layers bonded to a wall (`[[layers]]` with `wall = "bottom"` or `"top"` and
    /// `thickness`), made of the `[solid]` model.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub layers: Vec<Layer>,
    /// A generated bed: sets the domain, the grid and the cylinders (see geometry::lattice).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lattice: Option<crate::geometry::lattice::Lattice>,
    pub solver: Solver,
    pub time: Time,
    pub output: Output,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Domain {
    /// Lx, the periodic length along the flow.
    pub length: f64,
    /// Ly, the distance between the walls (or the y period).
    pub height: f64,
    pub cells_x: usize,
    pub cells_y: usize,
    pub y_boundary: YBoundary,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Fluid {
    pub viscosity: f64,
    pub density: f64,
    /// Keep rho (du/dt + div(u u)); false is the Stokes limit.
    pub inertia: bool,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Drive {
    /// Delta P across Lx, applied as the uniform body force Delta P / Lx.
    pub pressure_drop: f64,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum SolidModel {
    /// Rigid cylinders: one steady Stokes solve.
    Rigid,
    /// Hyper-elastic cylinders, tau = G (B - I), time-stepped to a steady state.
    NeoHookean,
    /// tau = 2 c1 B + 2 c2 (tr(B) B - B B) (minus its value at rest).
    MooneyRivlin,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Solid {
    pub model: SolidModel,
    /// G of the neo-Hookean model.
    pub shear_modulus: f64,
    /// Mooney-Rivlin constants (G = 2 (c1 + c2)).
    pub c1: f64,
    pub c2: f64,
    /// Radius of the rigid core that anchors each soft cylinder, as a fraction of its radius.
    pub core_radius_fraction: f64,
    /// kappa of the elastic tether: a restoring body force -kappa s (x - X) on the solid, X the
    /// rest position of the material now at x (the 2-D section of a pillar clamped at its base);
    /// a number, or a multiple of G / D^2; 0: none. Needs `band = "reference-map"`, which carries
    /// X. `Scene::tether_kappa` gives kappa itself.
    pub tether_stiffness: Stiffness,
    /// B goes to I where the solid fraction falls below this (there it carries little stress, and
    /// left alone it would grow without bound in the sheared interface band): smoothly, from the
    /// band's extended B at 1.5 times it to I at half of it (src/physics/transport.rs
    /// `band_weight`).
    pub b_reset_below: f64,
    /// What carries the solid's memory. "extrapolate": B and phi are transported, and B in the
    /// interface band (solid fraction from b_reset_below to 0.99) is copied from the solid interior
    /// next to it; "transport": the band's own flow deforms B there; "reference-map": the
    /// displacement from the rest shape is transported instead, and phi and B are derived from it
    /// (src/physics/refmap.rs).
    pub band: BandTreatment,
    /// With band = "reference-map": "per-body", each body's map its own (bodies near each other
    /// on different sheets, src/physics/refmap.rs `sheets_of`), or "shared", one map for all,
    /// extrapolated from both bodies where their bands meet.
    pub maps: MapSharing,
    /// k_c of the contact between bodies on their own maps: within 2 cells of another body's
    /// surface a body's solid is pushed away by a force density up to k_c G / h
    /// (src/physics/contact.rs); 0: none.
    pub contact_stiffness: f64,
    /// The velocity that carries phi: "solid" (default), the mixture velocity with the interface
    /// band moving with the solid it bounds (src/physics/interface.rs); "mixture", the mixture
    /// velocity itself, with which the fluid sliding past the band drags solid along the surface
    /// (at beta = 1 the solid then yields after G t / mu ~ 110). Not used by band =
    /// "reference-map", which derives phi from the transported map.
    pub interface_velocity: InterfaceVelocity,
    /// How a step takes the elastic stress. "linearised": its increment over the step,
    /// s G dt (grad u) diag(B), on the new velocity (an anisotropic viscosity); "stabilised": the
    /// old stress alone, with the isotropic viscosity s G dt lambda_max(B) added on the new velocity
    /// and taken back on the old one (src/physics/solid.rs `StressStep`).
    pub stress_step: StressStep,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum StressStep {
    Linearised,
    Stabilised,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum InterfaceVelocity {
    Solid,
    Mixture,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum BandTreatment {
    Extrapolate,
    Transport,
    ReferenceMap,
}

/// A scene value written as a number or as text (`dt = "auto"`, `max_time = "40 mu/G"`).
#[derive(Deserialize)]
#[serde(untagged)]
enum NumberOrText {
    Number(f64),
    Text(String),
}

/// A time step: a number, or "auto".
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimeStep {
    Auto,
    Fixed(f64),
}

impl Serialize for TimeStep {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            TimeStep::Auto => s.serialize_str("auto"),
            TimeStep::Fixed(v) => s.serialize_f64(*v),
        }
    }
}

impl<'de> Deserialize<'de> for TimeStep {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        match NumberOrText::deserialize(d)? {
            NumberOrText::Number(v) => Ok(TimeStep::Fixed(v)),
            NumberOrText::Text(t) if t == "auto" => Ok(TimeStep::Auto),
            NumberOrText::Text(t) => Err(serde::de::Error::custom(format!(
                "dt = {t:?}: a number or \"auto\""
            ))),
        }
    }
}

/// The tether's kappa (`solid.tether_stiffness`): a number, or a multiple of G / D^2 (written
/// `"100 G/D^2"`, D the cylinders' mean diameter), so that a sweep over G holds every point by
/// the same kappa D^2 / G and its k depends on beta alone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stiffness {
    Absolute(f64),
    PerModulus(f64),
}

impl Stiffness {
    /// kappa for shear modulus `g` and diameter `d`.
    pub fn at(self, g: f64, d: f64) -> f64 {
        match self {
            Stiffness::Absolute(k) => k,
            Stiffness::PerModulus(n) => n * g / (d * d),
        }
    }

    /// The number as written (kappa, or kappa D^2 / G).
    pub fn value(self) -> f64 {
        match self {
            Stiffness::Absolute(v) | Stiffness::PerModulus(v) => v,
        }
    }
}

impl std::fmt::Display for Stiffness {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Stiffness::Absolute(k) => write!(f, "{k}"),
            Stiffness::PerModulus(n) => write!(f, "{n} G/D^2"),
        }
    }
}

impl Serialize for Stiffness {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Stiffness::Absolute(k) => s.serialize_f64(*k),
            Stiffness::PerModulus(_) => s.serialize_str(&self.to_string()),
        }
    }
}

impl<'de> Deserialize<'de> for Stiffness {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(
            match number_or_multiple(
                d,
                "G/D^2",
                "a stiffness, or a multiple of G / D^2 such as \"100 G/D^2\"",
            )? {
                (v, false) => Stiffness::Absolute(v),
                (n, true) => Stiffness::PerModulus(n),
            },
        )
    }
}

/// The hard stop of a soft run: a time, or a number of relaxation times mu / G (written
/// `"40 mu/G"`), so that one sweep stops every G at the same G t / mu.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MaxTime {
    Absolute(f64),
    Relaxations(f64),
}

impl MaxTime {
    /// The stop as a time, for a solid whose relaxation time is `relax` = mu / G.
    pub fn at(self, relax: f64) -> f64 {
        match self {
            MaxTime::Absolute(t) => t,
            MaxTime::Relaxations(n) => n * relax,
        }
    }

    fn value(self) -> f64 {
        match self {
            MaxTime::Absolute(v) | MaxTime::Relaxations(v) => v,
        }
    }
}

impl std::fmt::Display for MaxTime {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MaxTime::Absolute(t) => write!(f, "{t}"),
            MaxTime::Relaxations(n) => write!(f, "{n} mu/G"),
        }
    }
}

impl Serialize for MaxTime {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            MaxTime::Absolute(t) => s.serialize_f64(*t),
            MaxTime::Relaxations(_) => s.serialize_str(&self.to_string()),
        }
    }
}

impl<'de> Deserialize<'de> for MaxTime {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(
            match number_or_multiple(
                d,
                "mu/G",
                "a time, or a number of relaxation times such as \"40 mu/G\"",
            )? {
                (v, false) => MaxTime::Absolute(v),
                (n, true) => MaxTime::Relaxations(n),
            },
        )
    }
}

/// A scene value written as a number, or as a multiple of `unit` (`"40 mu/G"`): the number, and
/// whether it came with the unit. Refused text is told what the key takes (`what`).
fn number_or_multiple<'de, D: serde::Deserializer<'de>>(
    d: D,
    unit: &str,
    what: &str,
) -> Result<(f64, bool), D::Error> {
    let bad = |t: &str| serde::de::Error::custom(format!("{t:?}: {what}"));
    match NumberOrText::deserialize(d)? {
        NumberOrText::Number(v) => Ok((v, false)),
        NumberOrText::Text(t) => t
            .trim()
            .strip_suffix(unit)
            .and_then(|n| n.trim().parse::<f64>().ok())
            .map(|n| (n, true))
            .ok_or_else(|| bad(&t)),
    }
}

/// Most transport sub-steps a flow step may take (`time.transport_substeps`).
pub const MAX_TRANSPORT_SUBSTEPS: usize = 1000;

/// Largest `time.shape_cfl`: the solid's shape moves at most this many cells in one flow step.
pub const MAX_SHAPE_CFL: f64 = 2.0;

/// Time stepping of soft scenes.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Time {
    /// "auto": dt = min(dt_max, cfl dx / (speed of the solid's shape), transport_substeps x the
    /// transport's bound), growing by at most 1.5 per step (src/stepper/dt.rs).
    pub dt: TimeStep,
    /// Hard stop (a time, or "N mu/G"); a run that reaches it is reported as not steady.
    pub max_time: MaxTime,
    /// Largest step of the automatic dt (a time, or "N mu/G").
    pub dt_max: MaxTime,
    /// Largest automatic step once the flow has settled (q changed by less than 1% over the last
    /// 2 mu / G; src/stepper/dt.rs); none: `dt_max` throughout.
    pub dt_max_settled: Option<MaxTime>,
    /// Hard stop after this many steps in all (0: none); reported as not steady.
    pub max_steps: usize,
    /// Relative change of q over a window of 2 mu / G (twice in a row) that counts as steady.
    pub steady_tol: f64,
    /// Largest interface displacement per step, in cells (auto dt).
    pub cfl: f64,
    /// With transport sub-steps: the largest displacement of the solid's shape per flow step, in
    /// cells; each sub-step keeps `cfl`. None: as the sub-steps (`cfl`, or 0.45 with a fixed dt).
    pub shape_cfl: Option<f64>,
    /// Largest number of transport sub-steps per flow step: phi and B are carried by the step's
    /// flow in sub-steps that keep the transport bounded, so that the flow's dt is bound only by
    /// how far the solid's shape moves (1: one transport step per flow step, bound by both).
    pub transport_substeps: usize,
    /// Write a VTK snapshot every this many steps (0: only the final state).
    pub output_every: usize,
    /// Write checkpoint.json every this many steps (0: only at the end, on failure and on SIGINT/SIGTERM).
    pub checkpoint_every: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Solver {
    /// PETSc options file with the solver recipe; see `configs/*.opts`.
    pub options_file: String,
    /// PETSc options applied after the options file and PETSC_OPTIONS, before the command line's,
    /// e.g. "-ksp_rtol 1e-6".
    pub options: String,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct Output {
    /// Write the fields as VTK (ParaView).
    pub vtk: bool,
}

impl Default for Domain {
    fn default() -> Self {
        Domain {
            length: 1.0,
            height: 1.0,
            cells_x: 64,
            cells_y: 64,
            y_boundary: YBoundary::Walls,
        }
    }
}
impl Default for Fluid {
    fn default() -> Self {
        Fluid {
            viscosity: 1.0,
            density: 1.0,
            inertia: false,
        }
    }
}
impl Default for Drive {
    fn default() -> Self {
        Drive { pressure_drop: 1.0 }
    }
}
impl Default for Solid {
    fn default() -> Self {
        Solid {
            model: SolidModel::Rigid,
            shear_modulus: 1.0,
            c1: 0.5,
            c2: 0.0,
            core_radius_fraction: 0.5,
            tether_stiffness: Stiffness::Absolute(0.0),
            b_reset_below: 0.1,
            band: BandTreatment::Extrapolate,
            maps: MapSharing::PerBody,
            contact_stiffness: 1.0,
            interface_velocity: InterfaceVelocity::Solid,
            stress_step: StressStep::Stabilised,
        }
    }
}
impl Default for Time {
    fn default() -> Self {
        Time {
            dt: TimeStep::Auto,
            max_time: MaxTime::Absolute(200.0),
            dt_max: MaxTime::Relaxations(1.0),
            dt_max_settled: None,
            max_steps: 0,
            steady_tol: 1e-4,
            cfl: 0.25,
            shape_cfl: None,
            transport_substeps: 1,
            output_every: 0,
            checkpoint_every: 50,
        }
    }
}

impl Solid {
    /// The constitutive law of a soft model (None for rigid).
    pub fn constitutive(&self) -> Option<crate::physics::solid::Constitutive> {
        use crate::physics::solid::Constitutive;
        match self.model {
            SolidModel::Rigid => None,
            SolidModel::NeoHookean => Some(Constitutive::neo_hookean(self.shear_modulus)),
            SolidModel::MooneyRivlin => Some(Constitutive::MooneyRivlin {
                c1: self.c1,
                c2: self.c2,
            }),
        }
    }
}
impl Default for Solver {
    fn default() -> Self {
        Solver {
            options_file: "configs/schur_hypre.opts".into(),
            options: String::new(),
        }
    }
}
impl Default for Output {
    fn default() -> Self {
        Output { vtk: true }
    }
}

/// A scene that cannot be used, with where and why.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneError {
    /// The scene file, or `<built-in default scene>`.
    pub file: String,
    /// The offending key (dotted path), if one is to blame.
    pub key: Option<String>,
    pub message: String,
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.key {
            Some(k) => write!(f, "{}: {k}: {}", self.file, self.message),
            None => write!(f, "{}: {}", self.file, self.message),
        }
    }
}

impl std::error::Error for SceneError {}

/// A scene with where it came from, so relative paths resolve against its folder.
#[derive(Debug, Clone)]
pub struct LoadedScene {
    pub scene: Scene,
    /// The file it was read from; `None` for the built-in default.
    pub source: Option<PathBuf>,
    /// The generated bed, when the scene has a `[lattice]`.
    pub bed: Option<crate::geometry::lattice::Bed>,
}

impl LoadedScene {
    /// What the scene may run with but should not (a run prints them once, before it starts).
    pub fn warnings(&self) -> Vec<String> {
        let mut out = Vec::new();
        if let Some(l) = &self.scene.lattice {
            let gap_cells = l.gap * l.cells_per_diameter as f64;
            if gap_cells < GAP_CELLS_WARN {
                out.push(format!("the narrowest gap of the bed gets {gap_cells:.2} cells (fewer than {GAP_CELLS_WARN}); channel fluxes there are under-resolved"));
            }
        }
        out
    }

    /// The scene as run, as TOML that loads back to the same scene: a generated bed is written as
    /// its domain and cylinders, with the lattice that made it in a comment.
    pub fn as_run_toml(&self) -> String {
        let mut plain = self.scene.clone();
        let lattice = plain.lattice.take();
        let mut head = String::from("# The scene as run, with every default and override.\n");
        if let (Some(l), Some(bed)) = (lattice, &self.bed) {
            let l = toml::to_string(&l).unwrap_or_default();
            head.push_str(&format!(
                "# Generated from this [lattice] ({} of {} sites kept, porosity {:.4}):\n",
                bed.cylinders.len(),
                bed.sites,
                bed.porosity
            ));
            for line in l.lines() {
                head.push_str(&format!("#   {line}\n"));
            }
        }
        head + &toml::to_string_pretty(&plain).unwrap_or_default()
    }

    pub fn name(&self) -> String {
        self.source
            .as_ref()
            .map_or("<built-in default scene>".into(), |p| {
                p.display().to_string()
            })
    }
}

/// Reads a scene file (or the built-in default when `path` is `None`), applies `--set` overrides
/// in order and validates the result.
pub fn load(path: Option<&Path>, overrides: &[String]) -> Result<LoadedScene, SceneError> {
    let file = path.map_or("<built-in default scene>".to_string(), |p| {
        p.display().to_string()
    });
    let err = |key: Option<String>, message: String| SceneError {
        file: file.clone(),
        key,
        message,
    };
    let text = match path {
        Some(p) => std::fs::read_to_string(p)
            .map_err(|e| err(None, format!("cannot read the scene file: {e}")))?,
        None => DEFAULT_SCENE.to_string(),
    };
    parse(&text, path, overrides)
}

/// A scene from TOML text; `source` names it in messages and anchors relative paths.
pub fn parse(
    text: &str,
    source: Option<&Path>,
    overrides: &[String],
) -> Result<LoadedScene, SceneError> {
    let file = source.map_or("<built-in default scene>".to_string(), |p| {
        p.display().to_string()
    });
    let err = |key: Option<String>, message: String| SceneError {
        file: file.clone(),
        key,
        message,
    };
    let path = source;
    let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
        err(None, format!("not valid TOML: {}", e.message().trim()))
    })?;
    for o in overrides {
        apply_override(&mut table, o).map_err(|m| err(None, format!("--set {o}: {m}")))?;
    }
    // Read from the table's own text, so that an error's span names the key it is about.
    let written = toml::to_string(&table).map_err(|e| err(None, e.to_string()))?;
    let mut scene: Scene = toml::from_str(&written).map_err(|e: toml::de::Error| {
        let key = e.span().and_then(|span| key_at(&written, span.start));
        let message = in_words(e.message().trim());
        // A value given by --set is blamed on it, not on the file.
        let set = key.as_ref().and_then(|k| {
            overrides.iter().find(|o| {
                o.split_once('=').is_some_and(|(ok, _)| {
                    // An entry's index is not part of the key (`cylinders.0.radius`).
                    let named: Vec<&str> = ok
                        .trim()
                        .split('.')
                        .filter(|p| p.parse::<usize>().is_err())
                        .collect();
                    named.join(".") == *k
                })
            })
        });
        let file = match (set, key.as_deref().and_then(|k| line_of(text, k))) {
            (Some(o), _) => format!("--set {o}"),
            (None, Some(line)) => format!("{file}:{line}"),
            (None, None) => file.clone(),
        };
        SceneError { file, key, message }
    })?;
    let bed = expand_lattice(&mut scene).map_err(|(key, message)| err(Some(key), message))?;
    validate(&scene).map_err(|(key, message)| err(Some(key), message))?;
    Ok(LoadedScene {
        scene,
        source: path.map(Path::to_path_buf),
        bed,
    })
}

/// The line (from 1) of `text` that sets the dotted `key` (`section.key`, or `key` at the top):
/// the first `key = ...` under a `[section]` or `[[section]]` header.
fn line_of(text: &str, key: &str) -> Option<usize> {
    let (section, name) = key.rsplit_once('.').unwrap_or(("", key));
    let mut current = String::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if let Some(h) = line.strip_prefix('[') {
            current = h.trim_matches(['[', ']']).trim().to_string();
        } else if current == section
            && line
                .split_once('=')
                .is_some_and(|(k, _)| k.trim().trim_matches('"') == name)
        {
            return Some(n + 1);
        }
    }
    None
}

/// A deserialiser's message with Rust's type names in words.
fn in_words(message: &str) -> String {
    [
        ("expected usize", "expected a whole number (0 or more)"),
        ("expected u64", "expected a whole number (0 or more)"),
        ("expected i64", "expected a whole number"),
        ("expected f64", "expected a number"),
        ("expected a boolean", "expected true or false"),
        ("floating point `", "the number `"),
    ]
    .iter()
    .fold(message.to_string(), |m, (rust, words)| {
        m.replace(rust, words)
    })
}

/// The dotted key (`section.key`) whose line holds byte `at` of a TOML text written by
/// `toml::to_string`: the line's key under the last table header above it. None on a header line
/// or where the text has no key there.
fn key_at(text: &str, at: usize) -> Option<String> {
    let upto = text.get(..at)?;
    let line_start = upto.rfind('\n').map_or(0, |n| n + 1);
    let line = text[line_start..].lines().next()?;
    let key = line.split_once('=')?.0.trim().trim_matches('"');
    let section = upto[..line_start]
        .lines()
        .rev()
        .find_map(|l| {
            l.trim()
                .strip_prefix('[')
                .map(|h| h.trim_matches(['[', ']']))
        })
        .map(str::to_string);
    Some(match section {
        Some(sec) => format!("{sec}.{key}"),
        None => key.to_string(),
    })
}

/// Fewest grid cells across the narrowest gap of a bed: below it the scene is refused; below
/// `GAP_CELLS_WARN` it runs with a warning (a one-cell wall shift changes a channel flux by 10-20%).
pub const GAP_CELLS_MIN: f64 = 1.0;
pub const GAP_CELLS_WARN: f64 = 3.0;

/// Generates a `[lattice]` bed into the scene's domain, grid and cylinders.
fn expand_lattice(
    s: &mut Scene,
) -> Result<Option<crate::geometry::lattice::Bed>, (String, String)> {
    let Some(l) = s.lattice.clone() else {
        return Ok(None);
    };
    if s.domain != Domain::default() {
        return Err((
            "domain".into(),
            "given together with [lattice]: the lattice sets the domain and the grid (use lattice.columns, rows, diameter, cells_per_diameter)".into(),
        ));
    }
    if !s.cylinders.is_empty() {
        return Err((
            "cylinders".into(),
            "given together with [lattice]: the lattice places the cylinders".into(),
        ));
    }
    if !(l.diameter.is_finite() && l.diameter > 0.0) {
        return Err((
            "lattice.diameter".into(),
            format!("= {}: must be a finite number > 0", l.diameter),
        ));
    }
    if !(1..=4096).contains(&l.columns) || !(1..=4096).contains(&l.rows) {
        return Err((
            "lattice.columns".into(),
            format!(
                "columns = {}, rows = {}: each from 1 to 4096",
                l.columns, l.rows
            ),
        ));
    }
    if !(l.gap.is_finite() && (0.0..0.5).contains(&l.gap) && l.gap > 0.0) {
        return Err((
            "lattice.gap".into(),
            format!(
                "= {}: must be in (0, 0.5); 0 makes neighbouring cylinders touch",
                l.gap
            ),
        ));
    }
    if !(4..=1024).contains(&l.cells_per_diameter) {
        return Err((
            "lattice.cells_per_diameter".into(),
            format!("= {}: must be from 4 to 1024", l.cells_per_diameter),
        ));
    }
    let gap_cells = l.gap * l.cells_per_diameter as f64;
    if gap_cells < GAP_CELLS_MIN {
        return Err((
            "lattice.cells_per_diameter".into(),
            format!("= {}: the narrowest gap (gap x D) gets {gap_cells:.2} cells, at least {GAP_CELLS_MIN} is needed", l.cells_per_diameter),
        ));
    }
    let bed = l.generate();
    if bed.sites == 0 {
        return Err((
            "lattice.rows".into(),
            format!("= {}: no row of cylinders fits between the walls", l.rows),
        ));
    }
    if !(l.porosity.is_finite() && l.porosity > bed.full_porosity && l.porosity < 1.0) {
        return Err((
            "lattice.porosity".into(),
            format!("= {}: this lattice reaches porosities from {:.4} (no cylinder removed) to 1; choose a value in between", l.porosity, bed.full_porosity),
        ));
    }
    s.domain.length = bed.length;
    s.domain.height = bed.height;
    s.domain.cells_x = l.columns * l.cells_per_diameter;
    s.domain.cells_y = l.rows * l.cells_per_diameter;
    s.domain.y_boundary = YBoundary::Walls;
    s.cylinders = bed.cylinders.clone();
    Ok(Some(bed))
}

/// Checks every value against its allowed range; returns the key and the reason of the first failure.
pub fn validate(s: &Scene) -> Result<(), (String, String)> {
    validate_domain(s)?;
    validate_materials(s)?;
    if s.solid.model != SolidModel::Rigid {
        validate_soft(s)?;
        validate_time(s)?;
    }
    validate_layers(s)?;
    validate_cylinders(s)?;
    validate_overlaps(s)?;
    validate_solver(s)
}

/// `Ok` when `v` is finite and positive, else the key and why.
fn positive(key: &str, v: f64) -> Result<(), (String, String)> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err((key.into(), format!("= {v}: must be a finite number > 0")))
    }
}

/// The box and its cells.
fn validate_domain(s: &Scene) -> Result<(), (String, String)> {
    positive("domain.length", s.domain.length)?;
    positive("domain.height", s.domain.height)?;
    for (key, n) in [
        ("domain.cells_x", s.domain.cells_x),
        ("domain.cells_y", s.domain.cells_y),
    ] {
        if !(2..=16384).contains(&n) {
            return Err((
                key.into(),
                format!("= {n}: must be an integer from 2 to 16384"),
            ));
        }
    }
    let cells = s.domain.cells_x * s.domain.cells_y;
    if cells > 50_000_000 {
        return Err((
            "domain.cells_x".into(),
            format!("cells_x * cells_y = {cells}: at most 50000000 cells on one process"),
        ));
    }
    Ok(())
}

/// The fluid's and the solid's constants, and the drive.
fn validate_materials(s: &Scene) -> Result<(), (String, String)> {
    positive("fluid.viscosity", s.fluid.viscosity)?;
    positive("fluid.density", s.fluid.density)?;
    if !s.drive.pressure_drop.is_finite() {
        return Err((
            "drive.pressure_drop".into(),
            format!("= {}: must be a finite number", s.drive.pressure_drop),
        ));
    }
    if s.fluid.inertia && s.solid.model == SolidModel::Rigid {
        return Err(("fluid.inertia".into(), "= true: rigid scenes are one steady (inertia-free) Stokes solve; inertia applies to soft, time-stepped scenes".into()));
    }
    match s.solid.model {
        SolidModel::Rigid => {}
        SolidModel::NeoHookean => positive("solid.shear_modulus", s.solid.shear_modulus)?,
        SolidModel::MooneyRivlin => {
            positive("solid.c1", s.solid.c1)?;
            if !(s.solid.c2.is_finite() && s.solid.c2 >= 0.0) {
                return Err((
                    "solid.c2".into(),
                    format!("= {}: must be a finite number >= 0", s.solid.c2),
                ));
            }
        }
    }
    Ok(())
}

/// A soft scene's anchors, its B floor and its bodies.
fn validate_soft(s: &Scene) -> Result<(), (String, String)> {
    validate_anchors(s)?;
    let r = s.solid.b_reset_below;
    if !(r.is_finite() && (0.0..=0.66).contains(&r)) {
        return Err((
            "solid.b_reset_below".into(),
            format!(
                "= {r}: must be in [0, 0.66] (B goes to I between half and one and a half \
                 times it, below the solid interior's 0.99)"
            ),
        ));
    }
    let k = s.solid.contact_stiffness;
    if !(k.is_finite() && (0.0..=100.0).contains(&k)) {
        return Err((
            "solid.contact_stiffness".into(),
            format!("= {k}: must be in [0, 100] (the contact's force density in G / h; 0: none)"),
        ));
    }
    if s.cylinders.is_empty() && s.layers.is_empty() {
        return Err((
            "cylinders".into(),
            "none given: a soft scene needs at least one cylinder or layer".into(),
        ));
    }
    Ok(())
}

/// A soft scene's time keys.
fn validate_time(s: &Scene) -> Result<(), (String, String)> {
    if let TimeStep::Fixed(dt) = s.time.dt {
        positive("time.dt", dt)?;
    }
    positive("time.max_time", s.time.max_time.value())?;
    positive("time.dt_max", s.time.dt_max.value())?;
    if let Some(m) = s.time.dt_max_settled {
        positive("time.dt_max_settled", m.value())?;
    }
    if !(s.time.steady_tol.is_finite() && s.time.steady_tol > 0.0 && s.time.steady_tol < 1.0) {
        return Err((
            "time.steady_tol".into(),
            format!("= {}: must be in (0, 1)", s.time.steady_tol),
        ));
    }
    if !(s.time.cfl.is_finite() && s.time.cfl > 0.0 && s.time.cfl <= 0.5) {
        return Err((
            "time.cfl".into(),
            format!(
                "= {}: must be in (0, 0.5] (the transport is bounded up to 1/2)",
                s.time.cfl
            ),
        ));
    }
    if let Some(c) = s.time.shape_cfl {
        if !(c.is_finite() && c > 0.0 && c <= MAX_SHAPE_CFL) {
            return Err((
                "time.shape_cfl".into(),
                format!("= {c}: must be in (0, {MAX_SHAPE_CFL}] (cells per flow step)"),
            ));
        }
    }
    let n = s.time.transport_substeps;
    if !(1..=MAX_TRANSPORT_SUBSTEPS).contains(&n) {
        return Err((
            "time.transport_substeps".into(),
            format!("= {n}: must be in 1..={MAX_TRANSPORT_SUBSTEPS}"),
        ));
    }
    Ok(())
}

/// Some cylinder in a box periodic in y (nothing else resists the drive); each cylinder inside the
/// box, off the walls unless its core is fixed to them, and smaller than its periodic image's
/// distance.
fn validate_cylinders(s: &Scene) -> Result<(), (String, String)> {
    if s.domain.y_boundary == YBoundary::Periodic && s.cylinders.is_empty() {
        return Err(("domain.y_boundary".into(), "= \"periodic\" with no cylinders: nothing resists the drive, the flow has no steady state".into()));
    }
    let (lx, ly) = (s.domain.length, s.domain.height);
    for (k, c) in s.cylinders.iter().enumerate() {
        let key = |f: &str| format!("cylinders[{k}].{f}");
        positive(&key("radius"), c.radius)?;
        if !(c.x.is_finite() && (0.0..lx).contains(&c.x)) {
            return Err((
                key("x"),
                format!(
                    "= {}: the centre must lie in [0, {lx}) (domain.length)",
                    c.x
                ),
            ));
        }
        if !(c.y.is_finite() && (0.0..=ly).contains(&c.y)) {
            return Err((
                key("y"),
                format!(
                    "= {}: the centre must lie in [0, {ly}] (domain.height)",
                    c.y
                ),
            ));
        }
        // A cylinder may cross a wall only where it is fixed to it: a rigid one is a bump on the
        // wall, a soft one must have its rigid core reach the wall (a soft layer anchored there).
        let crosses = c.y - c.radius < 0.0 || c.y + c.radius > ly;
        let core = match s.solid.model {
            SolidModel::Rigid => c.radius,
            _ => s.solid.core_radius_fraction * c.radius,
        };
        let anchored = c.y - core <= 0.0 || c.y + core >= ly;
        if s.domain.y_boundary == YBoundary::Walls && crosses && !anchored {
            return Err((
                key("y"),
                format!(
                    "= {} with radius {}: the cylinder crosses a wall (y in [0, {ly}]) but its rigid core \
                     (radius {core}) does not reach it; move it inside or centre it within {core} of the wall",
                    c.y, c.radius
                ),
            ));
        }
        if 2.0 * c.radius
            >= lx.min(if s.domain.y_boundary == YBoundary::Periodic {
                ly
            } else {
                f64::INFINITY
            })
        {
            return Err((
                key("radius"),
                format!(
                    "= {}: the cylinder would overlap its own periodic image",
                    c.radius
                ),
            ));
        }
    }
    Ok(())
}

/// The solver's options file and extra options.
fn validate_solver(s: &Scene) -> Result<(), (String, String)> {
    if s.solver.options_file.trim().is_empty() {
        return Err((
            "solver.options_file".into(),
            "is empty: name a PETSc options file, e.g. configs/schur_hypre.opts".into(),
        ));
    }
    if let Some(first) = s.solver.options.split_whitespace().next() {
        if !first.starts_with('-') {
            return Err((
                "solver.options".into(),
                format!(
                    "= {:?}: PETSc options begin with '-', e.g. \"-ksp_rtol 1e-6 -ksp_monitor\"",
                    s.solver.options
                ),
            ));
        }
    }
    Ok(())
}

/// How a soft scene's cylinders are held: a rigid core of `solid.core_radius_fraction` of the
/// radius, an elastic tether of `solid.tether_stiffness`, or both; a cylinder with neither drifts
/// with the drive and has no steady state.
fn validate_anchors(s: &Scene) -> Result<(), (String, String)> {
    let f = s.solid.core_radius_fraction;
    if !(f.is_finite() && (0.0..1.0).contains(&f)) {
        return Err((
            "solid.core_radius_fraction".into(),
            format!("= {f}: must be in [0, 1) (0: no core, the tether holds the cylinders)"),
        ));
    }
    let written = s.solid.tether_stiffness;
    let kappa = written.value();
    if !(kappa.is_finite() && kappa >= 0.0) {
        return Err((
            "solid.tether_stiffness".into(),
            format!("= {written}: must be a finite number >= 0 (0: no tether)"),
        ));
    }
    if matches!(written, Stiffness::PerModulus(_)) && kappa > 0.0 && s.cylinders.is_empty() {
        return Err((
            "solid.tether_stiffness".into(),
            format!("= \"{written}\": D is the cylinders' mean diameter, and the scene has none; give kappa as a number"),
        ));
    }
    if kappa > 0.0 && s.solid.band != BandTreatment::ReferenceMap {
        return Err((
            "solid.tether_stiffness".into(),
            format!(
                "= {kappa} with solid.band = {}: the tether pulls each point to its rest position, \
                 which only the reference map carries; set solid.band = \"reference-map\"",
                serde_json::to_string(&s.solid.band).unwrap_or_default()
            ),
        ));
    }
    if f == 0.0 && kappa == 0.0 && !s.cylinders.is_empty() && s.drive.pressure_drop != 0.0 {
        return Err((
            "solid.core_radius_fraction".into(),
            "= 0 with solid.tether_stiffness = 0: nothing holds the cylinders against the drive; \
             give them a core (in (0, 1)) or a tether (> 0)"
                .into(),
        ));
    }
    Ok(())
}

/// Layers: soft, between walls, at most one per wall, leaving a gap between them.
fn validate_layers(s: &Scene) -> Result<(), (String, String)> {
    let ly = s.domain.height;
    let mut total = 0.0;
    for (k, layer) in s.layers.iter().enumerate() {
        let key = |f: &str| format!("layers[{k}].{f}");
        if s.solid.model == SolidModel::Rigid {
            return Err((
                "layers".into(),
                "a layer is made of the [solid] model: set solid.model to \"neo-hookean\" or \"mooney-rivlin\"".into(),
            ));
        }
        if s.domain.y_boundary != YBoundary::Walls {
            return Err((
                key("wall"),
                "a layer is bonded to a wall: needs domain.y_boundary = \"walls\"".into(),
            ));
        }
        let h = layer.thickness;
        if !(h.is_finite() && h > 0.0 && h < ly) {
            return Err((
                key("thickness"),
                format!("= {h}: must be in (0, {ly}) (domain.height)"),
            ));
        }
        if s.layers[..k].iter().any(|o| o.wall == layer.wall) {
            return Err((
                key("wall"),
                format!("= {:?}: that wall already has a layer", layer.wall),
            ));
        }
        total += h;
        if total >= ly {
            return Err((
                key("thickness"),
                format!("= {h}: the layers fill the channel (thicknesses add up to {total}, domain.height = {ly}); leave a gap"),
            ));
        }
    }
    Ok(())
}

/// Bodies that overlap at rest: two cylinders (with their periodic images), or a cylinder and a
/// layer (a cylinder anchored in the wall under the layer is still refused).
fn validate_overlaps(s: &Scene) -> Result<(), (String, String)> {
    let (lx, ly) = (s.domain.length, s.domain.height);
    let periodic_y = s.domain.y_boundary == YBoundary::Periodic;
    for (k, a) in s.cylinders.iter().enumerate() {
        for (m, b) in s.cylinders.iter().enumerate().skip(k + 1) {
            let gap = a.gap(b, lx, ly, periodic_y);
            if gap < 0.0 {
                return Err((
                    format!("cylinders[{m}]"),
                    format!(
                        "overlaps cylinders[{k}] at rest by {:.3e}: bodies must not overlap",
                        -gap
                    ),
                ));
            }
        }
        for (m, layer) in s.layers.iter().enumerate() {
            let (y0, y1) = layer.span(ly);
            if a.y + a.radius > y0 && a.y - a.radius < y1 {
                return Err((
                    format!("cylinders[{k}]"),
                    format!("overlaps layers[{m}] (y from {y0} to {y1}) at rest: bodies must not overlap"),
                ));
            }
        }
    }
    Ok(())
}

impl Scene {
    /// The tether's kappa: `solid.tether_stiffness` as a number, or its multiple of G / D^2 with
    /// the solid's G and D the cylinders' mean diameter (0 without a soft solid).
    pub fn tether_kappa(&self) -> f64 {
        let g = self.solid.constitutive().map_or(0.0, |c| c.shear_modulus());
        let n = self.cylinders.len().max(1) as f64;
        let d = 2.0 * self.cylinders.iter().map(|c| c.radius).sum::<f64>() / n;
        self.solid.tether_stiffness.at(g, d)
    }

    /// The scene's own PETSc options (`solver.options`), one argument per word.
    pub fn petsc_options(&self) -> Vec<String> {
        self.solver
            .options
            .split_whitespace()
            .map(str::to_string)
            .collect()
    }

    pub fn grid(&self) -> MacGrid {
        MacGrid::new(
            self.domain.cells_x,
            self.domain.cells_y,
            self.domain.length,
            self.domain.height,
            self.domain.y_boundary,
        )
    }
}

/// Where a scene's options file is: the path as given (relative to the working directory), else
/// relative to the scene's folder, else a shipped file of that name (compiled in).
#[derive(Debug, Clone, PartialEq)]
pub enum OptionsSource {
    File(PathBuf),
    Shipped {
        name: &'static str,
        text: &'static str,
    },
}

pub fn resolve_options_file(scene: &LoadedScene) -> Result<OptionsSource, SceneError> {
    let given = Path::new(&scene.scene.solver.options_file);
    let mut tried = vec![given.to_path_buf()];
    if given.is_file() {
        return Ok(OptionsSource::File(given.to_path_buf()));
    }
    if let Some(dir) = scene.source.as_ref().and_then(|p| p.parent()) {
        let p = dir.join(given);
        if p.is_file() {
            return Ok(OptionsSource::File(p));
        }
        tried.push(p);
    }
    let file_name = given.file_name().and_then(|f| f.to_str()).unwrap_or("");
    let in_configs = given
        .parent()
        .is_none_or(|p| p.as_os_str().is_empty() || p.ends_with("configs"));
    if in_configs {
        if let Some((name, text)) = SHIPPED_OPTIONS.iter().find(|(n, _)| *n == file_name) {
            return Ok(OptionsSource::Shipped { name, text });
        }
    }
    let tried: Vec<String> = tried.iter().map(|p| p.display().to_string()).collect();
    let shipped: Vec<&str> = SHIPPED_OPTIONS.iter().map(|(n, _)| *n).collect();
    Err(SceneError {
        file: scene.name(),
        key: Some("solver.options_file".into()),
        message: format!(
            "= {:?}: no such file (looked at {}); shipped files are configs/{}",
            scene.scene.solver.options_file,
            tried.join(", "),
            shipped.join(", configs/")
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load_str(text: &str, sets: &[&str]) -> Result<Scene, SceneError> {
        let dir = std::env::temp_dir().join(format!("softbed-scene-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let f = dir.join(format!("s{n}.toml"));
        std::fs::write(&f, text).unwrap();
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        load(Some(&f), &sets).map(|l| l.scene)
    }

    #[test]
    fn default_scene_is_valid() {
        let s = load(None, &[]).unwrap();
        assert!(!s.scene.cylinders.is_empty());
    }

    #[test]
    fn unknown_key_is_named() {
        let e = load_str("[domain]\ncels_x = 4\n", &[]).unwrap_err();
        assert!(e.to_string().contains("cels_x"), "{e}");
    }

    #[test]
    fn bad_values_name_key_and_range() {
        let e = load_str("[fluid]\nviscosity = -1.0\n", &[]).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("fluid.viscosity"));
        assert!(e.message.contains("> 0"), "{e}");
        let e = load_str("[domain]\ncells_x = 0\n", &[]).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("domain.cells_x"));
        let e = load_str("[[cylinders]]\nx = 2.0\ny = 0.5\nradius = 0.1\n", &[]).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("cylinders[0].x"));
        // Crossing a wall: refused for a soft cylinder whose core (radius 0.05) stays clear of it,
        // accepted for a rigid one (a bump on the wall) and for a soft one anchored by its core.
        let soft = "[solid]\nmodel = \"neo-hookean\"\ncore_radius_fraction = 0.5\n";
        let crossing = "[[cylinders]]\nx = 0.5\ny = 0.93\nradius = 0.1\n";
        let e = load_str(&format!("{soft}{crossing}"), &[]).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("cylinders[0].y"));
        assert!(e.message.contains("rigid core"), "{e}");
        load_str(crossing, &[]).unwrap();
        load_str(
            &format!("{soft}[[cylinders]]\nx = 0.5\ny = 0.97\nradius = 0.1\n"),
            &[],
        )
        .unwrap();
    }

    #[test]
    fn a_tether_in_units_of_g_over_d_squared_follows_the_modulus() {
        let text = "[solid]\nmodel = \"neo-hookean\"\nband = \"reference-map\"\n\
                    core_radius_fraction = 0\ntether_stiffness = \"100 G/D^2\"\n\
                    [[cylinders]]\nx = 0.5\ny = 0.5\nradius = 0.2\n";
        for g in [0.5, 3.0] {
            let s = load_str(text, &[&format!("solid.shear_modulus={g}")]).unwrap();
            assert_eq!(s.solid.tether_stiffness, Stiffness::PerModulus(100.0));
            approx::assert_relative_eq!(
                s.tether_kappa(),
                100.0 * g / (0.4 * 0.4),
                max_relative = 1e-12
            );
        }
        // Written back as it was given, so the scene as run loads to the same kappa.
        let s = load_str(text, &[]).unwrap();
        assert!(toml::to_string(&s)
            .unwrap()
            .contains("tether_stiffness = \"100 G/D^2\""));
        let e = load_str(text, &["solid.tether_stiffness=\"100 G/D\""]).unwrap_err();
        assert!(e.message.contains("G/D^2"), "{e}");
        let e = load_str(text, &["solid.tether_stiffness=\"-1 G/D^2\""]).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("solid.tether_stiffness"), "{e}");
    }

    #[test]
    fn anchors_layers_and_overlaps_are_refused_before_compute() {
        let soft = "[solid]\nmodel = \"neo-hookean\"\nband = \"reference-map\"\n";
        let cylinder = "[[cylinders]]\nx = 0.5\ny = 0.5\nradius = 0.2\n";
        let refused = |text: &str, sets: &[&str], key: &str, words: &str| {
            let e = load_str(text, sets).unwrap_err();
            assert_eq!(e.key.as_deref(), Some(key), "{e}");
            assert!(e.message.contains(words), "{e}");
        };
        let plain = format!("{soft}{cylinder}");
        refused(
            &plain,
            &["solid.tether_stiffness=-1"],
            "solid.tether_stiffness",
            ">= 0",
        );
        refused(
            &plain,
            &["solid.core_radius_fraction=0"],
            "solid.core_radius_fraction",
            "nothing holds",
        );
        // Without a drive nothing needs holding; a tether alone holds the cylinder.
        load_str(
            &plain,
            &["solid.core_radius_fraction=0", "drive.pressure_drop=0"],
        )
        .unwrap();
        load_str(
            &plain,
            &["solid.core_radius_fraction=0", "solid.tether_stiffness=10"],
        )
        .unwrap();
        // The tether pulls towards the rest position, which only the reference map carries.
        refused(
            &plain,
            &["solid.tether_stiffness=10", "solid.band=\"extrapolate\""],
            "solid.tether_stiffness",
            "reference-map",
        );
        let layer =
            |wall: &str, h: f64| format!("[[layers]]\nwall = \"{wall}\"\nthickness = {h}\n");
        load_str(&format!("{soft}{}", layer("bottom", 0.25)), &[]).unwrap();
        refused(
            &format!("{soft}{}", layer("top", 1.0)),
            &[],
            "layers[0].thickness",
            "(0, 1)",
        );
        refused(
            &format!("{soft}{}{}", layer("bottom", 0.5), layer("top", 0.5)),
            &[],
            "layers[1].thickness",
            "fill the channel",
        );
        refused(
            &format!("{soft}{}{}", layer("top", 0.1), layer("top", 0.2)),
            &[],
            "layers[1].wall",
            "already has a layer",
        );
        refused(&layer("bottom", 0.2), &[], "layers", "[solid] model");
        refused(
            &format!("{soft}{cylinder}{}", layer("bottom", 0.35)),
            &[],
            "cylinders[0]",
            "overlaps layers[0]",
        );
        refused(
            &format!("{soft}{cylinder}[[cylinders]]\nx = 0.75\ny = 0.5\nradius = 0.1\n"),
            &[],
            "cylinders[1]",
            "overlaps cylinders[0]",
        );
        // Across the periodic seam in x too.
        refused(
            &format!("{soft}[[cylinders]]\nx = 0.05\ny = 0.5\nradius = 0.1\n[[cylinders]]\nx = 0.9\ny = 0.5\nradius = 0.1\n"),
            &[],
            "cylinders[1]",
            "overlaps cylinders[0]",
        );
    }

    #[test]
    fn every_scene_key_is_in_the_guide() {
        // Every key of the schema (a cylinder, a layer and a lattice present, so that their keys
        // are too; None values serialise as null) must appear in docs/guide/scenes.md, as
        // `section.key`, `key` or `key = ` (the TOML example).
        let guide = include_str!("../../docs/guide/scenes.md");
        let scene = Scene {
            cylinders: vec![crate::geometry::Cylinder {
                x: 0.5,
                y: 0.5,
                radius: 0.1,
            }],
            layers: vec![crate::geometry::Layer {
                wall: crate::geometry::Wall::Bottom,
                thickness: 0.1,
            }],
            lattice: Some(crate::geometry::lattice::Lattice::default()),
            ..Scene::default()
        };
        let value = serde_json::to_value(&scene).unwrap();
        let mut missing = Vec::new();
        for (section, body) in value.as_object().unwrap() {
            let body = match body {
                serde_json::Value::Array(items) => &items[0],
                other => other,
            };
            for key in body.as_object().unwrap().keys() {
                let named = [
                    format!("`{section}.{key}`"),
                    format!("`{key}`"),
                    format!("\n{key} = "),
                ]
                .iter()
                .any(|form| guide.contains(form.as_str()));
                if !named {
                    missing.push(format!("{section}.{key}"));
                }
            }
        }
        assert!(missing.is_empty(), "docs/guide/scenes.md lacks {missing:?}");
    }

    #[test]
    fn a_value_of_the_wrong_kind_is_refused_naming_its_key() {
        let soft =
            "[solid]\nmodel = \"neo-hookean\"\n[[cylinders]]\nx = 0.5\ny = 0.5\nradius = 0.2\n";
        for (set, key, words) in [
            (
                "solid.stress_step=\"foo\"",
                "solid.stress_step",
                "linearised",
            ),
            ("solid.band=\"foo\"", "solid.band", "reference-map"),
            ("solid.maps=\"foo\"", "solid.maps", "per-body"),
            ("time.cfl=\"foo\"", "time.cfl", "expected a number"),
            ("solid.bogus=1", "solid.bogus", "unknown field"),
            (
                "cylinders.0.radius=\"big\"",
                "cylinders.radius",
                "expected a number",
            ),
        ] {
            let e = load_str(soft, &[set]).unwrap_err();
            assert_eq!(e.key.as_deref(), Some(key), "{set}: {e}");
            assert!(e.message.contains(words), "{set}: {e}");
            // Blamed on the --set that gave it, not on the scene file.
            if !words.contains("unknown") {
                assert_eq!(e.file, format!("--set {set}"), "{e}");
            }
        }
        // In the file: its line, and Rust's type names in words.
        let e = load_str(&format!("{soft}[domain]\ncells_x = 1.5\n"), &[]).unwrap_err();
        assert!(e.file.ends_with(":8"), "{e}");
        assert!(
            e.message.contains("expected a whole number (0 or more)"),
            "{e}"
        );
    }

    #[test]
    fn max_time_in_relaxation_times() {
        let soft = "[solid]\nmodel = \"neo-hookean\"\nshear_modulus = 4.0\n\n\
                    [[cylinders]]\nx = 0.5\ny = 0.5\nradius = 0.2\n";
        let s = load_str(soft, &["time.max_time=40 mu/G"]).unwrap();
        assert_eq!(s.time.max_time, MaxTime::Relaxations(40.0));
        assert_eq!(s.time.max_time.at(0.25), 10.0);
        assert_eq!(s.time.max_time.to_string(), "40 mu/G");
        let e = load_str(soft, &["time.max_time=40 G/mu"]).unwrap_err();
        assert!(e.to_string().contains("\"40 mu/G\""), "{e}");
        let s = load_str(soft, &["time.dt_max=4 mu/G"]).unwrap();
        assert_eq!(s.time.dt_max, MaxTime::Relaxations(4.0));
        let e = load_str(soft, &["time.dt_max=0"]).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("time.dt_max"), "{e}");
        assert_eq!(load_str(soft, &[]).unwrap().time.dt_max_settled, None);
        let s = load_str(soft, &["time.dt_max_settled=2 mu/G"]).unwrap();
        assert_eq!(s.time.dt_max_settled, Some(MaxTime::Relaxations(2.0)));
        let e = load_str(soft, &["time.dt_max_settled=-2"]).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("time.dt_max_settled"), "{e}");
        let e = load_str(soft, &["time.max_time=-1 mu/G"]).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("time.max_time"), "{e}");
    }

    #[test]
    fn malformed_toml_names_the_file() {
        let e = load_str("[domain\nlength = 1\n", &[]).unwrap_err();
        assert!(e.to_string().contains(".toml: not valid TOML"), "{e}");
    }

    #[test]
    fn lattice_sets_domain_grid_and_cylinders() {
        let l = load(
            Some(Path::new(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/configs/bed_8x9.toml"
            ))),
            &["lattice.cells_per_diameter=34".into()],
        )
        .unwrap();
        let bed = l.bed.unwrap();
        assert_eq!(
            (l.scene.domain.cells_x, l.scene.domain.cells_y),
            (8 * 34, 9 * 34)
        );
        assert!((l.scene.domain.length - 1.76).abs() < 1e-12);
        assert_eq!(l.scene.cylinders.len(), bed.sites - bed.removed);
        assert!((bed.porosity - 0.42).abs() < 0.01);
    }

    #[test]
    fn bad_lattices_are_refused_before_compute() {
        let bed = "[lattice]\ncolumns = 8\nrows = 9\n";
        let e = load_str(&format!("{bed}porosity = 0.1\n"), &[]).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("lattice.porosity"), "{e}");
        assert!(e.message.contains("no cylinder removed"), "{e}");
        let e = load_str(&format!("{bed}gap = 0.0\n"), &[]).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("lattice.gap"), "{e}");
        let e = load_str(&format!("{bed}gap = 0.05\ncells_per_diameter = 10\n"), &[]).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("lattice.cells_per_diameter"), "{e}");
        assert!(e.message.contains("narrowest gap"), "{e}");
        let e = load_str(
            &format!("{bed}[[cylinders]]\nx = 0.5\ny = 0.5\nradius = 0.1\n"),
            &[],
        )
        .unwrap_err();
        assert_eq!(e.key.as_deref(), Some("cylinders"), "{e}");
        let e = load_str(bed, &["domain.cells_x=100"]).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("domain"), "{e}");
    }

    #[test]
    fn overrides_apply_in_order() {
        let s = load_str(
            "[drive]\npressure_drop = 2.0\n",
            &[
                "drive.pressure_drop=5",
                "domain.y_boundary=periodic",
                "cylinders.0.radius=0.3",
            ],
        );
        // cylinders.0 does not exist in this scene.
        assert!(s.is_err());
        let s = load_str(
            "[[cylinders]]\nx = 0.5\ny = 0.5\nradius = 0.1\n",
            &["drive.pressure_drop=5", "cylinders.0.radius=0.3"],
        )
        .unwrap();
        assert_eq!(s.drive.pressure_drop, 5.0);
        assert_eq!(s.cylinders[0].radius, 0.3);
    }
}
