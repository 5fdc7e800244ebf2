//! Transport of the fluid fraction phi and of the left Cauchy-Green tensor B by the flow.
//!
//! - phi: conservative, bounded, sharp. THINC reconstruction (Xiao et al. 2005, beta = 2 by
//!   default) of the face fluxes in interface cells, first-order upwind elsewhere, directionally
//!   split with the dilation correction of Weymouth & Yue (2010): each sweep adds c dt du_d/dx_d with
//!   c = [phi^n > 1/2] fixed over the sweeps, which sum to zero for a divergence-free flow; exactly
//!   conservative and bounded for a Courant number up to 1/2 per direction.
//! - B: dB/dt + u . grad B = L B + B L^T (upper convected), split as the push-forward
//!   B <- F B F^T (symmetric positive definite by construction), then monotone first-order upwind
//!   advection, a convex combination of neighbouring tensors (so SPD is kept), projected back to
//!   det B = 1 (B / sqrt(det B)), which the incompressible solid keeps exactly. Where B_xy lives at
//!   the nodes (`BField::node_xy`), it gets the same two steps there, with the node's compact shear
//!   rate and velocity, and det B = 1 is then restored at the centres by scaling B_xx and B_yy. F is the Cayley
//!   (midpoint) step F = (I - dt L / 2)^-1 (I + dt L / 2): second order, and det F = 1 exactly when
//!   tr L = 0, so det B stays 1 in a divergence-free cell. (F = I + dt L would multiply det B by
//!   1 + dt^2 omega^2 per step in a rotating cell.)

use super::solid::{BField, Interior, Sym2};
use crate::grid::{MacGrid, YBoundary};
use crate::physics::stokes::Flow;
use ndarray::Array2;

/// A phase fraction within this of 0 or 1 counts as pure: THINC leaves such cells to upwind.
pub const TRACE: f64 = 1e-10;

/// Cells with at least this much solid are the interface proper: they move with the solid
/// (`interface`) and keep the Courant number below `time.cfl` (`stepper`), where THINC is bounded.
pub const INTERFACE_SOLID: f64 = 1e-3;

/// Cells with more solid than this but less than `INTERFACE_SOLID` hold a trace: they keep the
/// Courant number below 1 (`stepper`). Where it exceeds 1/2 the flux falls back to upwind, whose
/// overshoot (clipped) is of the size of the trace. Cells with less do not bound dt.
pub const COURANT_TRACE: f64 = 1e-6;

/// ln cosh x without overflow.
fn ln_cosh(x: f64) -> f64 {
    let a = x.abs();
    a + (-2.0 * a).exp().ln_1p() - std::f64::consts::LN_2
}

/// Volume (in units of the cell) that leaves a cell through its downstream face when the fraction
/// `courant` (0..1) of the cell is swept, given the cell's upstream neighbour, itself and its
/// downstream neighbour. THINC where the cell is an interface cell between monotone neighbours
/// and the Courant number is at most 1/2, upwind otherwise (beyond 1/2 THINC's outflow, capped at
/// the cell's content, would leave an overshoot of the size of the cell).
pub fn thinc_flux(up: f64, centre: f64, down: f64, courant: f64, beta: f64) -> f64 {
    let monotone = (down - centre) * (centre - up) > 0.0;
    if !(monotone && centre > TRACE && centre < 1.0 - TRACE && courant <= 0.5) {
        return centre * courant;
    }
    let (lo, hi) = (up.min(down), up.max(down));
    let delta = hi - lo;
    let alpha = if down > up { 1.0 } else { -1.0 };
    let c = ((centre - lo) / delta).clamp(1e-12, 1.0 - 1e-12);
    // Position of the jump xi~ in [0, 1] from the cell average (closed form of the tanh profile).
    let q = (beta * (2.0 * c - 1.0) / alpha).exp();
    let e = beta.exp();
    let z = (q - e) / (1.0 / e - q);
    let jump = z.ln() / (2.0 * beta);
    let swept = courant;
    let integral = lo * swept
        + 0.5
            * delta
            * (swept
                + alpha / beta
                    * (ln_cosh(beta * (1.0 - jump)) - ln_cosh(beta * (1.0 - swept - jump))));
    integral.clamp(0.0, centre.min(swept))
}

/// Advects phi over one step with the face velocities of `flow` (Courant number up to 1/2 per
/// direction in interface cells); `x_first` alternates the order of the sweeps.
pub fn advect_phi(
    grid: &MacGrid,
    flow: &Flow,
    phi: &mut Array2<f64>,
    dt: f64,
    beta: f64,
    x_first: bool,
) {
    let (nx, ny) = (grid.nx, grid.ny);
    let dilation_weight = phi.mapv(|p| if p > 0.5 { 1.0 } else { 0.0 });
    let sweep_x = |phi: &mut Array2<f64>| {
        let old = phi.clone();
        let mut flux = grid.zeros(); // through x-face (i, j), positive in +x
        for j in 0..ny {
            for i in 0..nx {
                let u = flow.u[[i, j]];
                let c = (u * dt / grid.dx).abs();
                let (w, e) = (grid.west(i), i);
                flux[[i, j]] = if u >= 0.0 {
                    thinc_flux(old[[grid.west(w), j]], old[[w, j]], old[[e, j]], c, beta)
                } else {
                    -thinc_flux(old[[grid.east(e), j]], old[[e, j]], old[[w, j]], c, beta)
                };
            }
        }
        for j in 0..ny {
            for i in 0..nx {
                let ie = grid.east(i);
                let div = (flow.u[[ie, j]] - flow.u[[i, j]]) * dt / grid.dx;
                phi[[i, j]] =
                    old[[i, j]] - (flux[[ie, j]] - flux[[i, j]]) + dilation_weight[[i, j]] * div;
            }
        }
    };
    let sweep_y = |phi: &mut Array2<f64>| {
        let old = phi.clone();
        let mut flux = grid.zeros(); // through y-face (i, j), positive in +y; zero on walls
        let cell = |old: &Array2<f64>, i: usize, j: Option<usize>, fallback: f64| {
            j.map_or(fallback, |j| old[[i, j]])
        };
        for j in 0..ny {
            let Some(js) = grid.south(j) else { continue };
            if grid.v_on_wall(j) {
                continue;
            }
            for i in 0..nx {
                let v = flow.v[[i, j]];
                let c = (v * dt / grid.dy).abs();
                flux[[i, j]] = if v >= 0.0 {
                    let up = cell(&old, i, grid.south(js), old[[i, js]]);
                    thinc_flux(up, old[[i, js]], old[[i, j]], c, beta)
                } else {
                    let up = cell(&old, i, grid.north(j), old[[i, j]]);
                    -thinc_flux(up, old[[i, j]], old[[i, js]], c, beta)
                };
            }
        }
        for j in 0..ny {
            for i in 0..nx {
                let (fn_, vn) = grid
                    .north(j)
                    .map_or((0.0, 0.0), |jn| (flux[[i, jn]], flow.v[[i, jn]]));
                let div = (vn - flow.v[[i, j]]) * dt / grid.dy;
                phi[[i, j]] = old[[i, j]] - (fn_ - flux[[i, j]]) + dilation_weight[[i, j]] * div;
            }
        }
    };
    if x_first {
        sweep_x(phi);
        sweep_y(phi);
    } else {
        sweep_y(phi);
        sweep_x(phi);
    }
    phi.mapv_inplace(|p| p.clamp(0.0, 1.0));
}

/// du/dy and dv/dx at node (i, j), the corner at (i dx, j dy), j in 0..=ny: compact differences of
/// the face velocities on either side, with the no-slip ghost at walls.
pub fn node_shear_rates(grid: &MacGrid, flow: &Flow, i: usize, j: usize) -> (f64, f64) {
    let (dx, dy) = (grid.dx, grid.dy);
    let above = if j < grid.ny {
        Some(j)
    } else {
        grid.north(grid.ny - 1)
    };
    let below = if j > 0 { Some(j - 1) } else { grid.south(0) };
    let dudy = match (above, below) {
        (Some(a), Some(b)) => (flow.u[[i, a]] - flow.u[[i, b]]) / dy,
        (Some(a), None) => 2.0 * flow.u[[i, a]] / dy,
        (None, Some(b)) => -2.0 * flow.u[[i, b]] / dy,
        (None, None) => 0.0,
    };
    let dvdx = match above {
        Some(jv) if !grid.v_on_wall(jv) => (flow.v[[i, jv]] - flow.v[[grid.west(i), jv]]) / dx,
        _ => 0.0,
    };
    (dudy, dvdx)
}

/// du/dx and dv/dy at the centre of cell (i, j): compact differences of its own faces.
fn normal_rates(grid: &MacGrid, flow: &Flow, i: usize, j: usize) -> (f64, f64) {
    let vn = grid.north(j).map_or(0.0, |jn| flow.v[[i, jn]]);
    (
        (flow.u[[grid.east(i), j]] - flow.u[[i, j]]) / grid.dx,
        (vn - flow.v[[i, j]]) / grid.dy,
    )
}

/// Velocity gradient L = grad u (L_ij = du_i/dx_j) at the centre of cell (i, j).
pub fn velocity_gradient(grid: &MacGrid, flow: &Flow, i: usize, j: usize) -> [[f64; 2]; 2] {
    let ie = grid.east(i);
    let (dudx, dvdy) = normal_rates(grid, flow, i, j);
    let corners =
        [(i, j), (ie, j), (i, j + 1), (ie, j + 1)].map(|(a, b)| node_shear_rates(grid, flow, a, b));
    let dudy = 0.25 * corners.iter().map(|c| c.0).sum::<f64>();
    let dvdx = 0.25 * corners.iter().map(|c| c.1).sum::<f64>();
    [[dudx, dudy], [dvdx, dvdy]]
}

/// `velocity_gradient` for the stretching of the solid's B: in a cell of solid interior (at least
/// `INTERIOR`), the shear is the mean over those of its corners that are solid interior themselves
/// (mean solid fraction around the node, `node_solid` = `grid.node_means(solid)`, at least
/// `INTERIOR`: the nodes whose B_xy is the solid's own, not the band's extension), or over all four
/// if none is. A corner on the interface band carries the fluid's slip past the solid; averaged
/// in, it stretched the outermost interior ring of a solid at rest for ever, and the solid crept
/// (docs/notebook/2026-12-24-soft-solids.md "Steady state").
pub fn solid_velocity_gradient(
    grid: &MacGrid,
    flow: &Flow,
    interior: &Array2<bool>,
    node_interior: &Array2<bool>,
    i: usize,
    j: usize,
) -> [[f64; 2]; 2] {
    let mut l = velocity_gradient(grid, flow, i, j);
    if !interior[[i, j]] {
        return l;
    }
    let ie = grid.east(i);
    let corners = [(i, j), (ie, j), (i, j + 1), (ie, j + 1)];
    let inside = corners.map(|c| node_interior[c]);
    if inside.iter().all(|&k| k) || !inside.iter().any(|&k| k) {
        return l;
    }
    let (mut dudy, mut dvdx, mut n) = (0.0, 0.0, 0.0);
    for (&(a, b), _) in corners.iter().zip(inside).filter(|(_, k)| *k) {
        let (r, c) = node_shear_rates(grid, flow, a, b);
        dudy += r;
        dvdx += c;
        n += 1.0;
    }
    l[0][1] = dudy / n;
    l[1][0] = dvdx / n;
    l
}

/// F = (I - dt L / 2)^-1 (I + dt L / 2).
pub fn cayley(l: [[f64; 2]; 2], dt: f64) -> [[f64; 2]; 2] {
    let h = 0.5 * dt;
    let (p00, p01, p10, p11) = (
        1.0 + h * l[0][0],
        h * l[0][1],
        h * l[1][0],
        1.0 + h * l[1][1],
    );
    let (m00, m01, m10, m11) = (
        1.0 - h * l[0][0],
        -h * l[0][1],
        -h * l[1][0],
        1.0 - h * l[1][1],
    );
    let det = m00 * m11 - m01 * m10;
    let (i00, i01, i10, i11) = (m11 / det, -m01 / det, -m10 / det, m00 / det);
    [
        [i00 * p00 + i01 * p10, i00 * p01 + i01 * p11],
        [i10 * p00 + i11 * p10, i10 * p01 + i11 * p11],
    ]
}

/// Stretches B by the Cayley step F (of `solid_velocity_gradient`) and advects it upwind with the
/// cell-centre velocity; where the
/// solid fraction is below `reset_below`, B is set back to I (it carries no stress there). Where
/// the shear lives at the nodes, it is stretched there with the node's own shear rate and advected
/// with the node's velocity, and the centres take the mean of their corners (`BField::sync_centres`).
pub fn advance_b(
    grid: &MacGrid,
    flow: &Flow,
    b: &mut BField,
    solid: &Array2<f64>,
    dt: f64,
    reset_below: f64,
) {
    let (nx, ny) = (grid.nx, grid.ny);
    let node_solid = grid.node_means(solid);
    let (interior, node_interior) = interior_for(b, solid, &node_solid);
    let node_xy = b
        .node_xy
        .is_some()
        .then(|| advance_node_shear(grid, flow, b, &node_solid, dt, reset_below));
    let mut stretched = b.clone();
    for j in 0..ny {
        for i in 0..nx {
            if solid[[i, j]] < reset_below {
                stretched.set(i, j, Sym2::IDENTITY);
                continue;
            }
            let l = solid_velocity_gradient(grid, flow, &interior, &node_interior, i, j);
            stretched.set(i, j, b.at(i, j).push_forward(cayley(l, dt)));
        }
    }
    for j in 0..ny {
        for i in 0..nx {
            if solid[[i, j]] < reset_below {
                b.set(i, j, Sym2::IDENTITY);
                continue;
            }
            let (uc, vc) = flow.centre_velocity(grid, i, j);
            let (cx, cy) = (uc * dt / grid.dx, vc * dt / grid.dy);
            let ix = if cx >= 0.0 {
                grid.west(i)
            } else {
                grid.east(i)
            };
            let jy = if cy >= 0.0 {
                grid.south(j)
            } else {
                grid.north(j)
            }
            .unwrap_or(j);
            let (wx, wy) = (cx.abs().min(1.0), cy.abs().min(1.0));
            let w0 = (1.0 - wx - wy).max(0.0);
            let (here, ex, ey) = (stretched.at(i, j), stretched.at(ix, j), stretched.at(i, jy));
            let mix = |f: fn(&Sym2) -> f64| w0 * f(&here) + wx * f(&ex) + wy * f(&ey);
            let norm = w0 + wx + wy;
            let mixed = Sym2 {
                xx: mix(|s| s.xx) / norm,
                xy: mix(|s| s.xy) / norm,
                yy: mix(|s| s.yy) / norm,
            };
            b.set(i, j, mixed.isochoric());
        }
    }
    if node_xy.is_some() {
        b.node_xy = node_xy;
        b.sync_centres(grid);
    }
}

/// The shear component at the nodes after one step: B at each node (its own shear, the normal
/// components of the cells around it) pushed forward by the Cayley step of the node's velocity
/// gradient (compact shear rates, normal rates averaged from the cells), then advected upwind with
/// the node's velocity (the mean of the faces on either side; zero on a wall) by the same convex
/// weights as the centres. Zero where the mean solid fraction around the node (`node_solid`) is
/// below `reset_below`.
fn advance_node_shear(
    grid: &MacGrid,
    flow: &Flow,
    b: &BField,
    node_solid: &Array2<f64>,
    dt: f64,
    reset_below: f64,
) -> Array2<f64> {
    let (nx, ny) = (grid.nx, grid.ny);
    let periodic = grid.y_boundary == YBoundary::Periodic;
    let rows = grid.node_rows();
    let (mut dudx, mut dvdy) = (grid.zeros(), grid.zeros());
    for ((i, j), v) in dudx.indexed_iter_mut() {
        (*v, dvdy[[i, j]]) = normal_rates(grid, flow, i, j);
    }
    let mut stretched = Array2::zeros((nx, ny + 1));
    let mut vel = Array2::from_elem((nx, ny + 1), (0.0, 0.0));
    for j in 0..rows {
        for i in 0..nx {
            if node_solid[[i, j]] < reset_below {
                continue;
            }
            let bn = b
                .at_node(grid, i, j)
                .expect("called only with the shear at the nodes");
            let (dudy, dvdx) = node_shear_rates(grid, flow, i, j);
            let l = [
                [grid.node_mean(&dudx, i, j), dudy],
                [dvdx, grid.node_mean(&dvdy, i, j)],
            ];
            stretched[[i, j]] = bn.push_forward(cayley(l, dt)).xy;
            let below = if j > 0 { Some(j - 1) } else { grid.south(0) };
            let on_wall = !periodic && (j == 0 || j == ny);
            if !on_wall {
                let (a, bl) = (j % ny, below.expect("an inner node has a row below"));
                vel[[i, j]] = (
                    0.5 * (flow.u[[i, a]] + flow.u[[i, bl]]),
                    0.5 * (flow.v[[grid.west(i), a]] + flow.v[[i, a]]),
                );
            }
        }
    }
    grid.repeat_first_node_row(&mut stretched);
    let mut out = Array2::zeros((nx, ny + 1));
    for j in 0..rows {
        for i in 0..nx {
            if node_solid[[i, j]] < reset_below {
                continue;
            }
            let (un, vn) = vel[[i, j]];
            let (cx, cy) = (un * dt / grid.dx, vn * dt / grid.dy);
            let ix = if cx >= 0.0 {
                grid.west(i)
            } else {
                grid.east(i)
            };
            let jy = match (cy >= 0.0, periodic) {
                (true, true) => (j + ny - 1) % ny,
                (false, true) => (j + 1) % ny,
                (true, false) => j.saturating_sub(1),
                (false, false) => (j + 1).min(ny),
            };
            let (wx, wy) = (cx.abs().min(1.0), cy.abs().min(1.0));
            let w0 = (1.0 - wx - wy).max(0.0);
            out[[i, j]] =
                (w0 * stretched[[i, j]] + wx * stretched[[ix, j]] + wy * stretched[[i, jy]])
                    / (w0 + wx + wy);
        }
    }
    grid.repeat_first_node_row(&mut out);
    out
}

/// Solid fraction from which a cell counts as solid interior, for the band treatment and the
/// solid-speed measure.
pub const INTERIOR: f64 = 0.99;

/// A cell or node that the band extension took as solid interior stays so until its solid
/// fraction falls below `INTERIOR - INTERIOR_HOLD`. Without it a cell sitting at the level
/// crossed it back and forth from one step to the next: on the soft 8 x 9 bed at beta = 5 two
/// cells within 1e-5 of 0.99 did so in 8 of 11 steps, the extension switching their B each time,
/// and the solid next to them never came to rest (docs/notebook/2026-12-24-soft-solids.md "Where the jumps come from").
pub const INTERIOR_HOLD: f64 = 1e-4;

/// The solid interior for the solid fractions `solid` (of cells, or the means around nodes): at
/// least `INTERIOR`, or at least `INTERIOR - INTERIOR_HOLD` where `held` (the last extension's,
/// the same shape: windows, gathers and checkpoints keep it) has it.
pub fn interior_of(solid: &Array2<f64>, held: Option<&Array2<f64>>) -> Array2<bool> {
    match held {
        Some(h) => ndarray::Zip::from(solid)
            .and(h)
            .map_collect(|&s, &k| s >= INTERIOR || (k > 0.5 && s >= INTERIOR - INTERIOR_HOLD)),
        None => solid.mapv(|s| s >= INTERIOR),
    }
}

/// The interior of cells and nodes for the solid fractions `solid` of the cells and `node_solid`
/// (`MacGrid::node_means`) of the nodes, held by `b`'s (see `interior_of`).
pub fn interior_for(
    b: &BField,
    solid: &Array2<f64>,
    node_solid: &Array2<f64>,
) -> (Array2<bool>, Array2<bool>) {
    let held = b.interior.as_ref();
    (
        interior_of(solid, held.map(|h| &h.cells)),
        interior_of(node_solid, held.map(|h| &h.nodes)),
    )
}

/// The interior that `b` holds, or (before the band extension first ran, or with no extension)
/// the one of the solid fraction `solid()` at the level alone (computed only then).
pub fn held_interior<'b>(
    grid: &MacGrid,
    b: &'b BField,
    solid: impl FnOnce() -> Array2<f64>,
) -> std::borrow::Cow<'b, Interior> {
    match &b.interior {
        Some(h) => std::borrow::Cow::Borrowed(h),
        None => {
            let solid = solid();
            std::borrow::Cow::Owned(Interior::from_masks(
                &interior_of(&solid, None),
                &interior_of(&grid.node_means(&solid), None),
            ))
        }
    }
}

/// How many cells of the rows `rows`, and nodes of the same rows (with the top row of nodes when
/// `top_nodes`: the wall above them), joined or left the solid interior from `before` to `after`.
/// Each one switches the band extension's sources: a node that leaves has its B_xy replaced by its
/// neighbours' mean, and q jumps (docs/notebook/2026-12-24-soft-solids.md "Where the jumps come from").
pub fn interior_changes(
    before: &Interior,
    after: &Interior,
    rows: std::ops::Range<usize>,
    top_nodes: bool,
) -> usize {
    let changed = |a: &Array2<f64>, b: &Array2<f64>, rows: std::ops::Range<usize>| {
        rows.map(|j| {
            a.column(j)
                .iter()
                .zip(b.column(j))
                .filter(|(x, y)| x != y)
                .count()
        })
        .sum::<usize>()
    };
    let node_rows = rows.start..rows.end + usize::from(top_nodes);
    changed(&before.cells, &after.cells, rows) + changed(&before.nodes, &after.nodes, node_rows)
}

/// The solid fraction below which the band is I, whatever the extension: half of `reset_below`.
fn band_floor(reset_below: f64) -> f64 {
    0.5 * reset_below
}

/// The share of the extended B that a band cell or node of solid fraction `s` keeps, the rest
/// taken from I: 0 up to `band_floor` (`reset_below` / 2), 1 from 3 `reset_below` / 2, smooth
/// (cubic) between.
/// A hard reset at `reset_below` switched the band's stress there at once whenever a node's solid
/// fraction crossed it, and the switch set the solid moving again (docs/notebook/2026-12-24-soft-solids.md "Where the jumps
/// come from"); the band holds no memory of its own, so taking it to I gradually loses nothing.
pub fn band_weight(s: f64, reset_below: f64) -> f64 {
    if reset_below <= 0.0 {
        return 1.0;
    }
    let t = ((s - band_floor(reset_below)) / reset_below).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// I + w (v - I) scaled to det 1: a band cell's B with the share `w` of the extended `v`.
fn toward_identity(v: Sym2, w: f64) -> Sym2 {
    Sym2 {
        xx: 1.0 + w * (v.xx - 1.0),
        xy: w * v.xy,
        yy: 1.0 + w * (v.yy - 1.0),
    }
    .isochoric()
}

/// Overwrites B in the interface band (reset_below / 2 <= s < INTERIOR) by the mean B of the
/// neighbouring interior cells, repeating outward (up to `passes` cells) where no neighbour is
/// interior yet, each cell then taken towards I by `band_weight`; band cells that none reaches get
/// B = I. The band then carries the stress of the solid it bounds instead of accumulating the
/// shear of the fluid that slides past it.
pub fn extrapolate_band(
    grid: &MacGrid,
    b: &mut BField,
    solid: &Array2<f64>,
    reset_below: f64,
    passes: usize,
) {
    let (nx, ny) = (grid.nx, grid.ny);
    let node_solid = grid.node_means(solid);
    let (interior, node_interior) = interior_for(b, solid, &node_solid);
    let mut known = interior.clone();
    for _ in 0..passes {
        let mut updates = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                let s = solid[[i, j]];
                if known[[i, j]] || s < band_floor(reset_below) {
                    continue;
                }
                let (mut sum, mut n) = (
                    Sym2 {
                        xx: 0.0,
                        xy: 0.0,
                        yy: 0.0,
                    },
                    0.0,
                );
                for jj in [grid.south(j), Some(j), grid.north(j)]
                    .into_iter()
                    .flatten()
                {
                    for ii in [grid.west(i), i, grid.east(i)] {
                        if known[[ii, jj]] && (ii, jj) != (i, j) {
                            let v = b.at(ii, jj);
                            sum = Sym2 {
                                xx: sum.xx + v.xx,
                                xy: sum.xy + v.xy,
                                yy: sum.yy + v.yy,
                            };
                            n += 1.0;
                        }
                    }
                }
                if n > 0.0 {
                    let mean = Sym2 {
                        xx: sum.xx / n,
                        xy: sum.xy / n,
                        yy: sum.yy / n,
                    };
                    updates.push((i, j, mean.isochoric()));
                }
            }
        }
        if updates.is_empty() {
            break;
        }
        for (i, j, v) in updates {
            b.set(i, j, v);
            known[[i, j]] = true;
        }
    }
    for ((i, j), &k) in known.indexed_iter() {
        if !k {
            b.set(i, j, Sym2::IDENTITY);
        } else if !interior[[i, j]] {
            let w = band_weight(solid[[i, j]], reset_below);
            if w < 1.0 {
                b.set(i, j, toward_identity(b.at(i, j), w));
            }
        }
    }
    if let Some(node) = b.node_xy.as_mut() {
        extrapolate_node_band(grid, node, &node_solid, &node_interior, reset_below, passes);
        b.sync_centres(grid);
    }
    b.interior = Some(Interior::from_masks(&interior, &node_interior));
}

/// `extrapolate_band` for the shear at the nodes, by the mean solid fraction around each node
/// (`s`, `MacGrid::node_means`; `interior`: the nodes of solid interior).
fn extrapolate_node_band(
    grid: &MacGrid,
    node: &mut Array2<f64>,
    s: &Array2<f64>,
    interior: &Array2<bool>,
    reset_below: f64,
    passes: usize,
) {
    let (nx, ny) = (grid.nx, grid.ny);
    let periodic = grid.y_boundary == YBoundary::Periodic;
    let rows = grid.node_rows();
    let mut known = interior.clone();
    let row = |j: usize, d: i64| -> Option<usize> {
        let k = j as i64 + d;
        if periodic {
            Some(k.rem_euclid(ny as i64) as usize)
        } else {
            (0..=ny as i64).contains(&k).then_some(k as usize)
        }
    };
    for _ in 0..passes {
        let mut updates = Vec::new();
        for j in 0..rows {
            for i in 0..nx {
                if known[[i, j]] || s[[i, j]] < band_floor(reset_below) {
                    continue;
                }
                let (mut sum, mut n) = (0.0, 0.0);
                for jj in [row(j, -1), Some(j), row(j, 1)].into_iter().flatten() {
                    for ii in [grid.west(i), i, grid.east(i)] {
                        if known[[ii, jj]] && (ii, jj) != (i, j) {
                            sum += node[[ii, jj]];
                            n += 1.0;
                        }
                    }
                }
                if n > 0.0 {
                    updates.push((i, j, sum / n));
                }
            }
        }
        if updates.is_empty() {
            break;
        }
        for (i, j, v) in updates {
            node[[i, j]] = v;
            known[[i, j]] = true;
        }
    }
    for j in 0..rows {
        for i in 0..nx {
            if !known[[i, j]] {
                node[[i, j]] = 0.0;
            } else if !interior[[i, j]] {
                node[[i, j]] *= band_weight(s[[i, j]], reset_below);
            }
        }
    }
    grid.repeat_first_node_row(node);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::YBoundary;

    #[test]
    fn thinc_flux_is_bounded_and_upwind_away_from_interfaces() {
        // Flat regions: plain upwind.
        assert_eq!(thinc_flux(1.0, 1.0, 1.0, 0.3, 2.0), 0.3);
        assert_eq!(thinc_flux(0.0, 0.0, 0.0, 0.3, 2.0), 0.0);
        // An interface cell: bounded by the material present and the swept volume.
        for &(up, c, down) in &[(0.0, 0.5, 1.0), (1.0, 0.3, 0.0), (0.0, 0.9, 1.0)] {
            for courant in [0.05, 0.2, 0.5] {
                let f = thinc_flux(up, c, down, courant, 2.0);
                assert!(
                    f >= 0.0 && f <= c.min(courant) && courant - f <= 1.0 - c + 1e-15,
                    "{up} {c} {down} {courant}: {f}"
                );
            }
        }
        // Sweeping the whole cell carries exactly its content.
        assert!((thinc_flux(0.0, 0.37, 1.0, 1.0, 2.0) - 0.37).abs() < 1e-12);
    }

    #[test]
    fn translation_conserves_and_stays_bounded_and_sharp() {
        let g = MacGrid::new(64, 8, 1.0, 0.125, YBoundary::Periodic);
        let mut phi = g.filled(1.0);
        for j in 0..g.ny {
            for i in 20..34 {
                phi[[i, j]] = 0.0;
            }
            phi[[19, j]] = 0.4;
            phi[[34, j]] = 0.7;
        }
        let flow = Flow {
            u: g.filled(1.0),
            v: g.zeros(),
            p: g.zeros(),
        };
        let total: f64 = phi.sum();
        let dt = 0.3 * g.dx;
        // Translate by one period: 64 / 0.3 steps of Courant 0.3 (213 steps, then the remainder).
        for k in 0..213 {
            advect_phi(&g, &flow, &mut phi, dt, 2.0, k % 2 == 0);
        }
        assert!((phi.sum() - total).abs() < 1e-10 * total);
        assert!(phi.iter().all(|&p| (0.0..=1.0).contains(&p)));
        // Sharp: after a whole period the interface is still at most three cells wide per side.
        let mixed = phi
            .row(0)
            .iter()
            .filter(|&&p| p > 1e-3 && p < 1.0 - 1e-3)
            .count();
        assert!(mixed <= 6, "{mixed} mixed cells: {:?}", phi.row(0));
    }

    #[test]
    fn rest_keeps_b_identity_and_shear_stretches_it_spd() {
        let g = MacGrid::new(6, 6, 1.0, 1.0, YBoundary::Walls);
        let mut b = BField::identity(&g);
        let solid = g.filled(1.0);
        let rest = Flow {
            u: g.zeros(),
            v: g.zeros(),
            p: g.zeros(),
        };
        for _ in 0..1000 {
            advance_b(&g, &rest, &mut b, &solid, 0.1, 0.01);
        }
        assert!(
            b.xx.iter().chain(b.yy.iter()).all(|&x| x == 1.0) && b.xy.iter().all(|&x| x == 0.0)
        );
        // Cayley: det F = 1 for a traceless L, whatever dt.
        let f = cayley([[0.3, 2.0], [-1.5, -0.3]], 0.7);
        assert!((f[0][0] * f[1][1] - f[0][1] * f[1][0] - 1.0).abs() < 1e-14);
        // Simple shear u = y: B_xy grows by dt per step in the interior, B stays SPD.
        let mut u = g.zeros();
        for ((_, j), x) in u.indexed_iter_mut() {
            *x = g.y_centre(j);
        }
        let shear = Flow {
            u,
            v: g.zeros(),
            p: g.zeros(),
        };
        for _ in 0..10 {
            advance_b(&g, &shear, &mut b, &solid, 0.01, 0.01);
        }
        let mid = b.at(3, 3);
        assert!((mid.xy - 0.1).abs() < 1e-12, "{mid:?}");
        assert!(b
            .xx
            .iter()
            .zip(b.yy.iter())
            .zip(b.xy.iter())
            .all(|((a, c), x)| a * c - x * x > 0.0 && *a > 0.0));
    }

    #[test]
    fn a_cell_crossing_the_interior_level_counts_with_the_nodes_that_cross_with_it() {
        // 6 x 6 between walls: a 2 x 2 block of solid; one of its cells falls below the level.
        let grid = MacGrid::new(6, 6, 1.0, 1.0, YBoundary::Walls);
        let mut before = grid.zeros();
        for (i, j) in [(2, 2), (3, 2), (2, 3), (3, 3)] {
            before[[i, j]] = 1.0;
        }
        let fresh = BField::identity(&grid);
        let held = held_interior(&grid, &fresh, || before.clone()).into_owned();
        let b = BField {
            interior: Some(held.clone()),
            ..fresh.clone()
        };
        // The interior after the solid fraction went to `after`, held from `before`'s.
        let next = |after: &Array2<f64>| {
            let (cells, nodes) = interior_for(&b, after, &grid.node_means(after));
            Interior::from_masks(&cells, &nodes)
        };
        assert_eq!(interior_changes(&held, &next(&before), 0..6, true), 0);
        let mut after = before.clone();
        // Within the hold below the level, nothing leaves; the level alone would count the cell.
        after[[3, 3]] = INTERIOR - 0.5 * INTERIOR_HOLD;
        assert_eq!(interior_changes(&held, &next(&after), 0..6, true), 0);
        let unheld = held_interior(&grid, &fresh, || after.clone());
        assert_eq!(interior_changes(&held, &unheld, 0..6, true), 1);
        // Only node (3, 3), the block's centre, has four solid cells. With the cell at 0.985 the
        // node's mean is (3 + 0.985) / 4 = 0.99625: the cell leaves the interior, the node stays.
        after[[3, 3]] = 0.985;
        assert_eq!(interior_changes(&held, &next(&after), 0..6, true), 1);
        // At 0.9 the node's mean is 0.975: both leave.
        after[[3, 3]] = 0.9;
        assert_eq!(interior_changes(&held, &next(&after), 0..6, true), 2);
        // Rows 0..3 hold neither the cell (row 3) nor the node (row 3).
        assert_eq!(interior_changes(&held, &next(&after), 0..3, false), 0);
        assert_eq!(interior_changes(&held, &next(&after), 3..6, true), 2);
    }

    #[test]
    fn the_slip_on_the_band_does_not_stretch_the_solid_interior() {
        // Solid in the lower half (rows 0-5), a band row (6, half solid), fluid above, sliding
        // past the solid at rest: u = 0 on the faces of rows 0-5, u = y - y_6 from row 6 up.
        let g = MacGrid::new(8, 12, 1.0, 1.0, YBoundary::Walls);
        let solid = Array2::from_shape_fn((g.nx, g.ny), |(_, j)| match j {
            0..=5 => 1.0,
            6 => 0.5,
            _ => 0.0,
        });
        let y6 = g.y_centre(6);
        let mut u = g.zeros();
        for ((_, j), x) in u.indexed_iter_mut() {
            *x = (g.y_centre(j) - y6 + g.dy).max(0.0) * (j >= 6) as u8 as f64;
        }
        let flow = Flow {
            u,
            v: g.zeros(),
            p: g.zeros(),
        };
        // Row 5, the outermost interior ring: its top corners are on the band (mean solid
        // fraction 0.75) and carry the slip's shear, half of which the plain centre rate takes.
        let plain = velocity_gradient(&g, &flow, 3, 5)[0][1];
        assert!((plain - 0.5).abs() < 1e-12, "{plain}");
        let (interior, node_interior) =
            interior_for(&BField::identity(&g), &solid, &g.node_means(&solid));
        assert_eq!(
            solid_velocity_gradient(&g, &flow, &interior, &node_interior, 3, 5)[0][1],
            0.0
        );
        // A band cell keeps the plain rate; the interior's B is not stretched, however long.
        assert_eq!(
            solid_velocity_gradient(&g, &flow, &interior, &node_interior, 3, 6),
            velocity_gradient(&g, &flow, 3, 6)
        );
        let mut b = BField::identity(&g);
        // Sheared B in the interior, as a loaded solid holds it.
        for j in 0..6 {
            for i in 0..g.nx {
                b.set(
                    i,
                    j,
                    Sym2 {
                        xx: 1.2,
                        xy: 0.3,
                        yy: 1.0 / 1.2 + 0.3 * 0.3 / 1.2,
                    },
                );
            }
        }
        if let Some(n) = b.node_xy.as_mut() {
            // Indexed [[i, j]]: node rows are columns of the array.
            for j in 0..=5 {
                n.column_mut(j).fill(0.3);
            }
        }
        b.sync_centres(&g);
        let before = b.at(0, 4);
        // Each step as the stepper takes it with band = "extrapolate": the band's B is then the
        // interior's, which the band's own shear would otherwise stretch.
        for _ in 0..100 {
            advance_b(&g, &flow, &mut b, &solid, 0.1, 0.01);
            extrapolate_band(&g, &mut b, &solid, 0.01, 3);
        }
        // (Row 0 is on the wall, whose nodes hold no shear.)
        for j in 1..6 {
            for i in 0..g.nx {
                let now = b.at(i, j);
                assert!(
                    (now.xx - before.xx).abs() < 1e-12
                        && (now.xy - before.xy).abs() < 1e-12
                        && (now.yy - before.yy).abs() < 1e-12,
                    "cell ({i}, {j}): {now:?} against {before:?}"
                );
            }
        }
    }

    #[test]
    fn shear_at_the_nodes_resists_the_mode_that_the_centres_miss() {
        // u alternating from one row of faces to the next: its du/dy averaged to the centres is
        // zero, so B stored at the centres never strains and the solid gives no force against it.
        let g = MacGrid::new(8, 8, 1.0, 1.0, YBoundary::Periodic);
        let solid = g.filled(1.0);
        let mut u = g.zeros();
        for ((_, j), x) in u.indexed_iter_mut() {
            *x = if j % 2 == 0 { 1e-3 } else { -1e-3 };
        }
        let flow = Flow {
            u,
            v: g.zeros(),
            p: g.zeros(),
        };
        let model = crate::physics::solid::Constitutive::neo_hookean(1.0);
        for j in 0..g.ny {
            for i in 0..g.nx {
                assert_eq!(velocity_gradient(&g, &flow, i, j)[0][1], 0.0);
                assert!((node_shear_rates(&g, &flow, i, j).0.abs() - 2e-3 / g.dy).abs() < 1e-15);
            }
        }
        let force_against = |b: &BField| {
            let (fu, _) = crate::physics::solid::elastic_force(&g, &model, &solid, b);
            (
                fu.iter().map(|f| f.abs()).fold(0.0, f64::max),
                (&fu * &flow.u).sum(),
            )
        };
        let mut centred = BField::identity_centred(&g);
        advance_b(&g, &flow, &mut centred, &solid, 0.1, 0.01);
        assert_eq!(force_against(&centred).0, 0.0);
        let mut staggered = BField::identity(&g);
        advance_b(&g, &flow, &mut staggered, &solid, 0.1, 0.01);
        let (largest, power) = force_against(&staggered);
        // Each node strains by dt du/dy = 0.1 x 2e-3 / dy; the force, G d(B_xy)/dy, opposes u.
        let expected = 2.0 * 0.1 * 2e-3 / (g.dy * g.dy);
        assert!(
            (largest - expected).abs() < 1e-9 * expected,
            "{largest} vs {expected}"
        );
        assert!(power < 0.0);
        // Periodic in y: the last row of nodes repeats the first.
        let n = staggered.node_xy.as_ref().unwrap();
        assert!((0..g.nx).all(|i| n[[i, g.ny]] == n[[i, 0]]));
    }

    #[test]
    fn the_band_goes_to_identity_smoothly_across_the_reset_level() {
        assert_eq!(band_weight(0.05, 0.1), 0.0);
        assert_eq!(band_weight(0.15, 0.1), 1.0);
        assert!((band_weight(0.1, 0.1) - 0.5).abs() < 1e-15);
        // Columns 0-3 solid interior with a stretched B, column 4 a band cell of solid fraction
        // s, the rest fluid: the band cell's B after the extension, as s crosses the reset level.
        let g = MacGrid::new(8, 4, 1.0, 0.5, YBoundary::Periodic);
        let stretched = Sym2 {
            xx: 1.5,
            xy: 0.0,
            yy: 1.0 / 1.5,
        };
        let band_b = |s: f64| {
            let mut solid = g.zeros();
            let mut b = BField::identity_centred(&g);
            for j in 0..g.ny {
                for i in 0..4 {
                    solid[[i, j]] = 1.0;
                    b.set(i, j, stretched);
                }
                solid[[4, j]] = s;
            }
            extrapolate_band(&g, &mut b, &solid, 0.1, 3);
            b.at(4, 1)
        };
        // The weight's slope is at most 1.5 / reset_below, so over 2e-9 of solid fraction B_xx
        // moves by at most 1.5 / 0.1 x (1.5 - 1) x 2e-9 = 1.5e-8, before the scaling to det 1
        // (a hard reset moved it by 0.5 there).
        let (below, above) = (band_b(0.1 - 1e-9), band_b(0.1 + 1e-9));
        assert!(
            (below.xx - above.xx).abs() <= 1.5e-8,
            "{below:?} against {above:?}"
        );
        // Far enough in, the band holds the interior's B; far enough out, I.
        assert!((band_b(0.2).xx - 1.5).abs() < 1e-14);
        assert!((band_b(0.04).xx - 1.0).abs() < 1e-14);
        let half = band_b(0.1);
        assert!((half.det() - 1.0).abs() < 1e-14 && half.xx > 1.0 && half.xx < 1.5);
    }
}
