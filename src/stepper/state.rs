//! The state a step advances and a checkpoint holds, its history rows, and the state gathered
//! whole from the ranks' slabs.

use super::*;

/// One row of history.csv.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct HistoryRow {
    pub step: usize,
    pub t: f64,
    pub dt: f64,
    pub darcy_flux: f64,
    pub max_solid_speed: f64,
    pub min_eig_b: f64,
    pub det_b_min: f64,
    pub det_b_max: f64,
    pub elastic_energy: f64,
    pub ksp_iterations: usize,
    /// Transport sub-steps the step took (`time.transport_substeps`; 1 in older checkpoints).
    #[serde(default = "one")]
    pub transport_substeps: usize,
    /// Seconds of time stepping from the start of the run to the end of this step, summed over
    /// restarts (0 in older checkpoints).
    #[serde(default)]
    pub wall_seconds: f64,
    /// Cells and nodes that joined or left the solid interior in the step's transport
    /// (`transport::interior_changes`; 0 in older checkpoints).
    #[serde(default)]
    pub interior_changes: usize,
    /// The solid surface's smallest stretch along itself after the step (src/analysis/surface.rs;
    /// empty without a surface and in older checkpoints).
    #[serde(default)]
    pub min_surface_stretch: Option<f64>,
    /// Material cells and nodes of the step's new map whose grad xi was folded (inverted), given
    /// their neighbours' B (src/physics/refmap.rs; 0 without the map and in older checkpoints).
    #[serde(default)]
    pub map_folds: usize,
}

pub(super) fn one() -> usize {
    1
}

/// The state that a checkpoint holds. During a run on several ranks (a slab each, see
/// src/physics/slab.rs) the flow, phi and B hold the rank's window of rows; a state handed out
/// (to an observer, in a [`SoftSolution`]) is always whole.
#[derive(Debug, Clone)]
pub struct State {
    pub t: f64,
    pub step: usize,
    pub dt: f64,
    pub flow: Flow,
    pub phi: Array2<f64>,
    pub b: BField,
    /// The displacement field when `solid.band = "reference-map"` (phi and B derive from it).
    pub map: Option<ReferenceMap>,
}

/// The state as it is handed out: whole (on a slab gathered, collective).
pub(super) fn handed_out<'s>(
    state: &'s State,
    slab: Option<&Decomposition>,
) -> Result<Cow<'s, State>> {
    match slab {
        None => Ok(Cow::Borrowed(state)),
        Some(d) => whole_state(state, d).map(Cow::Owned),
    }
}

/// The whole state from a slab's (collective): phi and B gathered from every rank's own rows.
pub(super) fn whole_state(state: &State, d: &Decomposition) -> Result<State> {
    Ok(gathered_state(state, d, false)?.expect("every rank receives"))
}

/// The whole state on rank 0 alone (collective; None on the others).
pub(super) fn whole_state_on_root(state: &State, d: &Decomposition) -> Result<Option<State>> {
    gathered_state(state, d, true)
}

pub(super) fn gathered_state(
    state: &State,
    d: &Decomposition,
    to_root: bool,
) -> Result<Option<State>> {
    let (f, b) = (&state.flow, &state.b);
    let mut nodes: Vec<&Array2<f64>> = b.node_xy.iter().collect();
    let mut cells = vec![&f.u, &f.v, &f.p, &state.phi, &b.xx, &b.xy, &b.yy];
    if let Some(h) = &b.interior {
        cells.push(&h.cells);
        nodes.push(&h.nodes);
    }
    let gathered = if to_root {
        d.slab.gather_to_root(&cells, &nodes)?
    } else {
        Some(d.slab.gather(&cells, &nodes)?)
    };
    let Some((cells, nodes)) = gathered else {
        return Ok(None);
    };
    let mut cells = cells.into_iter();
    let mut next = || cells.next().expect("the cell fields gathered");
    let (flow, phi, xx, xy, yy) = (
        Flow {
            u: next(),
            v: next(),
            p: next(),
        },
        next(),
        next(),
        next(),
        next(),
    );
    let held = b.interior.is_some().then(&mut next);
    let mut nodes = nodes.into_iter();
    let node_xy = b.node_xy.is_some().then(|| nodes.next()).flatten();
    let interior = held.map(|cells| Interior {
        cells,
        nodes: nodes.next().expect("the interior's nodes gathered"),
    });
    Ok(Some(State {
        flow,
        phi,
        b: BField {
            xx,
            xy,
            yy,
            node_xy,
            interior,
        },
        map: state.map.clone(),
        ..*state
    }))
}

/// The state the run starts from: at rest (the bodies' shapes, B = I, no flow; the map at rest
/// when it carries the solids), or `resume`'s, checked against the scene; on a slab, the window's
/// rows of it. Also the history so far.
pub(super) fn initial_state(
    scene: &Scene,
    grid: &MacGrid,
    rest: &refmap::Bodies,
    first_dt: f64,
    slab: Option<&Decomposition>,
    resume: Option<(State, Vec<HistoryRow>)>,
) -> Result<(State, Vec<HistoryRow>)> {
    let (mut state, history) = match resume {
        // A state without a history (`softbed run --start-from`) starts as a run from rest
        // does, with the automatic first step.
        Some((s, h)) => {
            let mut s = resumed(scene, grid, rest, s)?;
            if h.is_empty() {
                s.dt = first_dt;
            }
            (s, h)
        }
        None => (at_rest(scene, grid, rest, first_dt), Vec::new()),
    };
    if state.map.is_none() {
        // A checkpoint from before the shear moved to the nodes.
        state.b.stagger(grid);
    }
    // On a slab the flow, phi and B are held as the window's rows from here on.
    if let Some(d) = slab {
        state.flow = d.slab.flow(&state.flow);
        state.phi = d.slab.cells(&state.phi);
        state.b = d.slab.b(&state.b);
    }
    Ok((state, history))
}

/// The scene at rest, its first step `dt`.
fn at_rest(scene: &Scene, grid: &MacGrid, rest: &refmap::Bodies, dt: f64) -> State {
    let map = (scene.solid.band == BandTreatment::ReferenceMap)
        .then(|| ReferenceMap::at_rest(grid, rest));
    let (phi, b) = match &map {
        Some(m) => (
            m.solid_fraction().mapv(|s| 1.0 - s),
            BField::identity_centred(grid),
        ),
        None => (
            bodies_fraction(grid, &scene.cylinders, &scene.layers).mapv(|s| 1.0 - s),
            BField::identity(grid),
        ),
    };
    State {
        t: 0.0,
        step: 0,
        dt,
        flow: Flow {
            u: grid.zeros(),
            v: grid.zeros(),
            p: grid.zeros(),
        },
        phi,
        b,
        map,
    }
}

/// A checkpoint's state, refused if its grid or its carrier is not the scene's; the map's solid
/// fractions derived from it.
fn resumed(scene: &Scene, grid: &MacGrid, rest: &refmap::Bodies, mut s: State) -> Result<State> {
    if (s.phi.dim(), s.b.xx.dim()) != ((grid.nx, grid.ny), (grid.nx, grid.ny)) {
        return Err(Error::Usage(format!(
            "the checkpoint's grid {:?} is not the scene's {} x {}",
            s.phi.dim(),
            grid.nx,
            grid.ny
        )));
    }
    if (scene.solid.band == BandTreatment::ReferenceMap) != s.map.is_some() {
        return Err(Error::Usage(
            "the checkpoint's solid.band does not match the scene's (the reference map is either in both or in neither)".into(),
        ));
    }
    if let Some(map) = &mut s.map {
        if map.sheets.len() != rest.sheets() {
            return Err(Error::Usage(format!(
                "the checkpoint holds the bodies' maps on {} sheet(s), the scene on {} (solid.maps \
                 = {}; a checkpoint written before the maps were per body holds one: restart it \
                 with solid.maps = \"shared\")",
                map.sheets.len(),
                rest.sheets(),
                serde_json::to_string(&scene.solid.maps).unwrap_or_default()
            )));
        }
        map.refresh(grid, rest);
    }
    Ok(s)
}
