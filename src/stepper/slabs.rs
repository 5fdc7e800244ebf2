//! The measures of a step taken over every rank's own rows when the grid is cut into slabs
//! (src/physics/slab.rs): each is collective on several ranks and plain on one.

use super::*;

/// The surface's stretch along itself (collective on several ranks: each measures its own rows).
pub(super) fn surface_over_ranks(
    grid: &MacGrid,
    b: &BField,
    solid: &Array2<f64>,
    slab: Option<&Decomposition>,
) -> Result<SurfaceStretch> {
    let Some(d) = slab else {
        return Ok(surface::surface_stretch(grid, b, solid));
    };
    let own = surface::surface_stretch_in(&d.slab.grid, b, solid, d.slab.own_in_window());
    let mut least = [own.min.unwrap_or(f64::INFINITY)];
    d.slab.comm.reduce_over_ranks(&mut least, Reduce::Min)?;
    let mut counts = [own.cells as f64, own.past_crease as f64];
    d.slab.comm.reduce_over_ranks(&mut counts, Reduce::Sum)?;
    Ok(SurfaceStretch {
        cells: counts[0] as usize,
        min: least[0].is_finite().then_some(least[0]),
        past_crease: counts[1] as usize,
    })
}

/// The flow's measures and the porosity of phi (on a slab: the window's, over every rank's own
/// rows, collective).
pub(super) fn step_measures(
    grid: &MacGrid,
    flow: &Flow,
    phi: &Array2<f64>,
    slab: Option<&Decomposition>,
) -> Result<FlowMeasures> {
    let Some(d) = slab else {
        return Ok(analysis::measure(grid, flow, phi));
    };
    let (sl, nx) = (&d.slab, grid.nx);
    let own = sl.own_in_window();
    // Each column's u summed over the own rows, and phi.
    let mut sums: Vec<f64> = (0..nx)
        .map(|i| own.clone().map(|j| flow.u[[i, j]]).sum())
        .collect();
    sums.push(phi.slice(ndarray::s![.., own.clone()]).sum());
    sl.comm.reduce_over_ranks(&mut sums, Reduce::Sum)?;
    let own_flow = |a: &Array2<f64>| {
        a.slice(ndarray::s![.., own.clone()])
            .fold(0.0f64, |m, x| m.max(x.abs()))
    };
    let mut largest = [
        own_flow(&flow.u).max(own_flow(&flow.v)),
        analysis::max_divergence(&sl.grid, flow, own.clone()),
    ];
    sl.comm.reduce_over_ranks(&mut largest, Reduce::Max)?;
    let q: Vec<f64> = sums[..nx].iter().map(|s| s * grid.dy).collect();
    let porosity = sums[nx] / (grid.nx * grid.ny) as f64;
    Ok(analysis::measures_from(
        grid, &q, largest[0], largest[1], porosity,
    ))
}

/// The speeds of the interface carried by `flow` (the velocity that carries phi, built from it),
/// for the next dt, over the solid fraction `solid`: on this rank's slab (`solid` its window's)
/// and then the largest over the ranks (collective), or on the whole grid.
pub(super) fn interface_speeds(
    scene: &Scene,
    grid: &MacGrid,
    slab: Option<&Decomposition>,
    flow: &Flow,
    solid: &Array2<f64>,
) -> Result<Speeds> {
    let part = Part::new(grid, slab, flow)?;
    part.speeds(&part.carrier(scene, solid), solid)
}

/// The speeds of the velocity `flow` over the solid fraction `solid` (on a slab, both the
/// window's, over the own rows; then the largest over the ranks, collective).
pub(super) fn speeds_over_ranks(
    grid: &MacGrid,
    slab: Option<&Decomposition>,
    flow: &Flow,
    solid: &Array2<f64>,
) -> Result<Speeds> {
    match slab {
        None => Ok(speeds(grid, flow, solid, 0..grid.ny)),
        Some(d) => {
            let sl = &d.slab;
            largest_over_ranks(sl.comm, speeds(&sl.grid, flow, solid, sl.own_in_window()))
        }
    }
}

/// Each speed's largest value over the ranks (collective).
pub(super) fn largest_over_ranks(comm: crate::petsc::Comm, own: Speeds) -> Result<Speeds> {
    Ok(Speeds {
        body: comm.max_over_ranks(own.body)?,
        shape: comm.max_over_ranks(own.shape)?,
        interface: comm.max_over_ranks(own.interface)?,
        trace: comm.max_over_ranks(own.trace)?,
    })
}

/// `transport::interior_changes` over the whole grid: each rank counts its own rows (the last
/// rank also the wall's row of nodes) of its window (collective).
pub(super) fn interior_changes_over_ranks(
    grid: &MacGrid,
    slab: Option<&Decomposition>,
    before: &Interior,
    after: &Interior,
) -> Result<usize> {
    let walls = grid.y_boundary == crate::grid::YBoundary::Walls;
    Ok(match slab {
        None => transport::interior_changes(before, after, 0..grid.ny, walls),
        Some(d) => {
            let sl = &d.slab;
            let top = walls && sl.own.end == sl.whole_rows();
            let own = transport::interior_changes(before, after, sl.own_in_window(), top);
            let mut n = [own as f64];
            sl.comm.reduce_over_ranks(&mut n, Reduce::Sum)?;
            n[0].round() as usize
        }
    })
}

/// The window's flow from this rank's rows `own` of the solution (collective), its pressure
/// with the mean over every rank's own free cells taken out, as [`stokes::unpack`] does.
pub(super) fn window_flow(
    grid: &MacGrid,
    d: &Decomposition,
    own: &[f64],
    assembled: &stokes::AssembledStokes,
) -> Result<Flow> {
    let sl = &d.slab;
    let x = d.window_unknowns(own)?;
    let mut flow = stokes::unpack_window(grid, sl.window.clone(), &x, assembled);
    drop(x);
    let (sum, count) =
        stokes::free_pressure(grid, &flow, sl.window.start, sl.own_in_window(), assembled);
    let mut totals = [sum, count as f64];
    sl.comm.reduce_over_ranks(&mut totals, Reduce::Sum)?;
    let mean = if totals[1] > 0.0 {
        totals[0] / totals[1]
    } else {
        0.0
    };
    stokes::shift_pressure(grid, &mut flow, sl.window.start, mean, assembled);
    Ok(flow)
}
