//! The velocity that moves the interface.
//!
//! In the one-continuum model phi is carried by the mixture velocity. On the grid the interface is
//! a band a few cells wide across which that velocity rises from the solid's to the fluid's, so the
//! band's share of solid is dragged along the surface by the fluid sliding past it, and a solid at
//! rest is slowly carried downstream: its shape keeps changing and q never settles. Here the band
//! moves with the solid instead: the mixture's streamfunction psi (at the nodes, u = d psi/dy,
//! v = -d psi/dx) is kept on nodes whose four cells are solid interior and extended outward, one
//! ring of nodes per pass, by the mean of the already known neighbours. "Interior" is taken at
//! four levels of the solid fraction (`SOURCES`, 0.96 to 0.99) and the corrections averaged: with
//! one level, each cell crossing it switches the carrier near it at once, and q(dt) is no longer
//! smooth (observed dt order 0.8 then 0.5 where the mixture velocity gives 1.04, 1.08). The carrier's
//! streamfunction is psi + w (psi_solid - psi), with w = 1 where the node's cells hold solid
//! (at least `FULL_SOLID`), falling to 0 where they hold a trace or none, and over the last
//! `TAPER_LEVELS` rings of the extension. The velocity added, the curl of w (psi_solid - psi), is
//! exactly divergence-free on the MAC grid, so the conservative phi transport stays conservative;
//! it is zero in the solid interior and wherever no solid is near.

use crate::grid::{MacGrid, YBoundary};
use crate::physics::stokes::Flow;
use crate::physics::transport::{COURANT_TRACE, INTERFACE_SOLID};
use ndarray::Array2;

/// The solid's velocity carries a node in full where its cells hold at least `INTERFACE_SOLID` of
/// solid, not at all where they hold at most `COURANT_TRACE`, and log-linearly in between: in a
/// narrow pore, where the bands of two bodies meet, the flux through the pore then passes where
/// there is almost no solid to carry.
const FULL_SOLID: f64 = INTERFACE_SOLID;
/// The solid fractions from which a node (all four of its cells) counts as solid interior, the
/// source of the extension: the correction is the mean over these, so that a cell crossing one of
/// them changes the carrier by a quarter only. (From 0.9 to 0.99 the inner band slides with the
/// fluid enough for q to drift by 0.9% over 160 mu/G at beta = 1.)
const SOURCES: [f64; 4] = [0.96, 0.97, 0.98, 0.99];
/// Rings of nodes (from the solid interior) over which the solid's streamfunction is extended at
/// full weight (a THINC band, from solid fraction 0.99 down to 1e-6, is four to five cells wide).
const SOLID_LEVELS: usize = 6;
/// Rings over which the weight then falls linearly to zero, so that the added velocity stays of
/// the size of the slip across the band wherever the extension ends (a fragment with no interior).
const TAPER_LEVELS: usize = 4;

/// Weight of the solid's velocity at a node whose cells hold at most `most` solid.
fn solid_weight(most: f64) -> f64 {
    if most <= COURANT_TRACE {
        0.0
    } else {
        ((most / COURANT_TRACE).log10() / (FULL_SOLID / COURANT_TRACE).log10()).min(1.0)
    }
}

/// A node's neighbour (di, dj in -1..=1): its stored index and the amount psi gains on the way
/// across a periodic seam; None beyond a wall.
struct Lift {
    nx: usize,
    ny: usize,
    periodic_y: bool,
    /// psi(i + nx, j) - psi(i, j): minus the flux across a row of y-faces.
    x_gain: f64,
    /// psi(i, j + ny) - psi(i, j) when y is periodic: the flux across a column of x-faces.
    y_gain: f64,
}

impl Lift {
    fn neighbour(&self, i: usize, j: usize, di: i64, dj: i64) -> Option<(usize, usize, f64)> {
        let (nx, ny) = (self.nx as i64, self.ny as i64);
        let (ii, jj) = (i as i64 + di, j as i64 + dj);
        let mut gain = self.x_gain * ii.div_euclid(nx) as f64;
        let jj = if self.periodic_y {
            gain += self.y_gain * jj.div_euclid(ny) as f64;
            jj.rem_euclid(ny)
        } else if (0..=ny).contains(&jj) {
            jj
        } else {
            return None;
        };
        Some((ii.rem_euclid(nx) as usize, jj as usize, gain))
    }

    /// The neighbours of node (i, j) (`rows` node rows), in the order of `neighbour` over dj, then
    /// di, from -1 to 1 without (0, 0); the count is below 8 only next to a wall. Away from the
    /// seams no index wraps and no gain applies.
    fn neighbours(&self, i: usize, j: usize, rows: usize) -> ([(usize, usize, f64); 8], usize) {
        let mut out = [(0, 0, 0.0); 8];
        let mut n = 0;
        if i > 0 && i + 1 < self.nx && j > 0 && j + 1 < rows {
            for jj in [j - 1, j, j + 1] {
                for ii in [i - 1, i, i + 1] {
                    if (ii, jj) != (i, j) {
                        out[n] = (ii, jj, 0.0);
                        n += 1;
                    }
                }
            }
            return (out, n);
        }
        for dj in -1..=1 {
            for di in -1..=1 {
                if (di, dj) != (0, 0) {
                    if let Some(found) = self.neighbour(i, j, di, dj) {
                        out[n] = found;
                        n += 1;
                    }
                }
            }
        }
        (out, n)
    }
}

/// Smallest and largest solid fraction of the cells around node (i, j) (`MacGrid::node_cells`).
fn node_range(grid: &MacGrid, solid: &Array2<f64>, i: usize, j: usize) -> (f64, f64) {
    grid.node_cells(i, j)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), c| {
            (lo.min(solid[c]), hi.max(solid[c]))
        })
}

/// What `add_correction` needs of the band at every source level, found once per carrier.
struct Band {
    /// At each node, the number of `SOURCES` levels at which it is solid interior (its cells'
    /// smallest solid fraction at least the level): it is a source at level s when `class > s`.
    class: Array2<u8>,
    /// The largest `class` of the node's neighbours: at level s the node borders the source when
    /// `reach > s`.
    reach: Array2<u8>,
    /// `solid_weight` of the node's largest solid fraction, at the nodes that are not a source at
    /// every level (the only ones the extension reaches); 0 elsewhere.
    weight: Array2<f64>,
}

impl Band {
    fn new(range: &Array2<(f64, f64)>, lift: &Lift, rows: usize) -> Self {
        let class = range.mapv(|(lo, _)| SOURCES.iter().filter(|&&s| lo >= s).count() as u8);
        let reach = Array2::from_shape_fn(class.dim(), |(i, j)| {
            let (list, n) = lift.neighbours(i, j, rows);
            list[..n]
                .iter()
                .map(|&(ii, jj, _)| class[[ii, jj]])
                .max()
                .unwrap_or(0)
        });
        let weight = Array2::from_shape_fn(class.dim(), |(i, j)| {
            if (class[[i, j]] as usize) < SOURCES.len() {
                solid_weight(range[[i, j]].1)
            } else {
                0.0
            }
        });
        Band {
            class,
            reach,
            weight,
        }
    }
}

/// Adds to `chi` the correction's streamfunction w (psi_solid - psi) at the own node rows, with the
/// solid's streamfunction extended from the nodes whose cells all hold at least `SOURCES[level]` of
/// solid. It is zero on the source itself (psi_solid = psi there) and wherever the extension does
/// not reach, so only the nodes it reaches are touched; zero on the walls, so that they stay
/// impermeable.
fn add_correction(
    grid: &MacGrid,
    psi: &Array2<f64>,
    band: &Band,
    lift: &Lift,
    level: usize,
    chi: &mut Array2<f64>,
) {
    let (nx, ny) = (grid.nx, grid.ny);
    let periodic_y = grid.y_boundary == YBoundary::Periodic;
    let rows = grid.node_rows();
    let level = level as u8;
    let mut known = band.class.mapv(|c| c > level);
    let mut psi_solid = psi.to_owned();
    let neighbours = |i: usize, j: usize| {
        let (list, n) = lift.neighbours(i, j, rows);
        list.into_iter().take(n)
    };
    // Each pass reaches the unknown nodes next to a known one: at first those next to the source,
    // then those next to the nodes the previous pass reached (the only ones that changed). Each
    // pass reads all its values before it sets any, so the order of a front does not matter.
    let mut queued = Array2::from_elem((nx, rows), false);
    let mut front = Vec::new();
    for j in 0..rows {
        for i in 0..nx {
            if band.class[[i, j]] <= level && band.reach[[i, j]] > level {
                queued[[i, j]] = true;
                front.push((i, j));
            }
        }
    }
    for ring in 1..=SOLID_LEVELS + TAPER_LEVELS {
        // The mean of the known neighbours, all read before any is set.
        let updates: Vec<(usize, usize, f64)> = front
            .iter()
            .filter_map(|&(i, j)| {
                let (mut sum, mut n) = (0.0, 0.0);
                for (ii, jj, gain) in neighbours(i, j) {
                    if known[[ii, jj]] {
                        sum += psi_solid[[ii, jj]] - gain;
                        n += 1.0;
                    }
                }
                (n > 0.0).then(|| (i, j, sum / n))
            })
            .collect();
        if updates.is_empty() {
            break;
        }
        let w = if ring <= SOLID_LEVELS {
            1.0
        } else {
            1.0 - (ring - SOLID_LEVELS) as f64 / (TAPER_LEVELS + 1) as f64
        };
        for &(i, j, value) in &updates {
            psi_solid[[i, j]] = value;
            known[[i, j]] = true;
            if periodic_y || (j != 0 && j != ny) {
                chi[[i, j]] += w * band.weight[[i, j]] * (value - psi[[i, j]]);
            }
        }
        front.clear();
        for &(i, j, _) in &updates {
            for (ii, jj, _) in neighbours(i, j) {
                if !known[[ii, jj]] && !queued[[ii, jj]] {
                    queued[[ii, jj]] = true;
                    front.push((ii, jj));
                }
            }
        }
    }
}

/// The mixture's streamfunction at the nodes (u = d psi/dy, v = -d psi/dx), along node row 0
/// from v, then up each column from u, with what it gains across the periodic seams.
pub struct Streamfunction {
    pub psi: Array2<f64>,
    /// psi(i + nx, j) - psi(i, j): minus the flux across a row of y-faces.
    pub x_gain: f64,
    /// psi(i, j + ny) - psi(i, j) when y is periodic: the flux across a column of x-faces.
    pub y_gain: f64,
}

impl Streamfunction {
    pub fn of(grid: &MacGrid, flow: &Flow) -> Self {
        let (nx, ny, dx, dy) = (grid.nx, grid.ny, grid.dx, grid.dy);
        let mut psi = Array2::zeros((nx, ny + 1));
        for i in 1..nx {
            psi[[i, 0]] = psi[[i - 1, 0]] - flow.v[[i - 1, 0]] * dx;
        }
        for i in 0..nx {
            for j in 0..ny {
                psi[[i, j + 1]] = psi[[i, j]] + flow.u[[i, j]] * dy;
            }
        }
        Streamfunction {
            psi,
            x_gain: -(0..nx).map(|i| flow.v[[i, 0]]).sum::<f64>() * dx,
            y_gain: (0..ny).map(|j| flow.u[[0, j]]).sum::<f64>() * dy,
        }
    }
}

/// The mixture flow with the interface band moving with the solid it bounds (module docs);
/// `solid` is the solid fraction 1 - phi the band is found from. The pressure is the flow's.
pub fn interface_velocity(grid: &MacGrid, flow: &Flow, solid: &Array2<f64>) -> Flow {
    interface_velocity_from(grid, flow, solid, &Streamfunction::of(grid, flow))
}

/// `interface_velocity` with the flow's streamfunction given (on a slab cut from a larger grid,
/// the larger grid's rows: psi is an integral from the bottom wall).
pub fn interface_velocity_from(
    grid: &MacGrid,
    flow: &Flow,
    solid: &Array2<f64>,
    stream: &Streamfunction,
) -> Flow {
    let (nx, ny, dx, dy) = (grid.nx, grid.ny, grid.dx, grid.dy);
    let periodic_y = grid.y_boundary == YBoundary::Periodic;
    let rows = grid.node_rows();
    let psi = &stream.psi;
    let lift = Lift {
        nx,
        ny,
        periodic_y,
        x_gain: stream.x_gain,
        y_gain: stream.y_gain,
    };
    let range = Array2::from_shape_fn((nx, rows), |(i, j)| node_range(grid, solid, i, j));
    let band = Band::new(&range, &lift, rows);
    let mut chi: Array2<f64> = Array2::zeros((nx, ny + 1));
    for level in 0..SOURCES.len() {
        add_correction(grid, psi, &band, &lift, level, &mut chi);
    }
    chi /= SOURCES.len() as f64;
    grid.repeat_first_node_row(&mut chi);
    let mut out = flow.clone();
    for j in 0..ny {
        for i in 0..nx {
            out.u[[i, j]] += (chi[[i, j + 1]] - chi[[i, j]]) / dy;
            if !grid.v_on_wall(j) {
                out.v[[i, j]] -= (chi[[grid.east(i), j]] - chi[[i, j]]) / dx;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A disc of solid at rest (solid fraction smeared over two cells) in a shear flow that slides
    /// past it: the band's velocity.
    fn disc_in_shear(y_boundary: YBoundary) -> (MacGrid, Flow, Array2<f64>) {
        let g = MacGrid::new(48, 40, 1.2, 1.0, y_boundary);
        let solid = Array2::from_shape_fn((g.nx, g.ny), |(i, j)| {
            let r = (g.x_centre(i) - 0.6).hypot(g.y_centre(j) - 0.5);
            (0.5 - (r - 0.25) / (2.0 * g.dx)).clamp(0.0, 1.0)
        });
        // The mixture velocity: zero in the interior, outside it a shear u = y - 1/2 that slides
        // past the band, plus a uniform stream (across the periodic seams when y is periodic),
        // from a streamfunction so that it is divergence-free.
        let (along, across) = match y_boundary {
            YBoundary::Walls => (0.3, 0.0),
            YBoundary::Periodic => (0.3, 0.2),
        };
        let psi = |x: f64, y: f64| {
            let r = (x - 0.6).hypot(y - 0.5);
            let fluid = ((r - 0.25) / 0.1).clamp(0.0, 1.0);
            fluid * (0.5 * (y - 0.5).powi(2) + along * (y - 0.5) - across * (x - 0.6))
        };
        let flow = Flow::from_streamfunction(&g, psi);
        (g, flow, solid)
    }

    fn divergence(g: &MacGrid, f: &Flow, i: usize, j: usize) -> f64 {
        let vn = g.north(j).map_or(0.0, |jn| f.v[[i, jn]]);
        (f.u[[g.east(i), j]] - f.u[[i, j]]) / g.dx + (vn - f.v[[i, j]]) / g.dy
    }

    #[test]
    fn band_moves_with_the_solid_and_the_flow_stays_divergence_free() {
        for yb in [YBoundary::Walls, YBoundary::Periodic] {
            let (g, flow, solid) = disc_in_shear(yb);
            let adv = interface_velocity(&g, &flow, &solid);
            let (mut band_before, mut band_after, mut far_change) = (0.0f64, 0.0f64, 0.0f64);
            let mut div = 0.0f64;
            for j in 0..g.ny {
                for i in 0..g.nx {
                    div = div.max(divergence(&g, &adv, i, j).abs());
                    let s = solid[[i, j]];
                    let (u0, v0) = flow.centre_velocity(&g, i, j);
                    let (u1, v1) = adv.centre_velocity(&g, i, j);
                    if s >= FULL_SOLID {
                        band_before = band_before.max(u0.hypot(v0));
                        band_after = band_after.max(u1.hypot(v1));
                    }
                    let r = (g.x_centre(i) - 0.6).hypot(g.y_centre(j) - 0.5);
                    if r > 0.25 + 14.0 * g.dx {
                        far_change = far_change.max((u1 - u0).hypot(v1 - v0));
                    }
                }
            }
            // Divergence-free to round-off relative to (largest speed) / dx.
            assert!(div < 1e-12 * 0.25 / g.dx, "{yb:?}: divergence {div}");
            // The solid is at rest: the fluid's sliding speed is gone from every cell with solid.
            assert!(band_before > 0.01, "{yb:?}: {band_before}");
            assert!(band_after < 1e-12, "{yb:?}: band speed {band_after}");
            // Away from the solid the flow is the mixture's, to the bit.
            assert_eq!(far_change, 0.0, "{yb:?}");
        }
    }

    #[test]
    fn a_disc_at_rest_keeps_its_shape_where_the_mixture_velocity_wears_it_away() {
        let (g, flow, solid) = disc_in_shear(YBoundary::Walls);
        let adv = interface_velocity(&g, &flow, &solid);
        let phi0 = solid.mapv(|s| 1.0 - s);
        let dt = 0.2 * g.dx / 0.8; // Courant 0.2 for the fastest fluid
        let advance = |carrier: &Flow| {
            let mut phi = phi0.clone();
            for step in 0..200 {
                crate::physics::transport::advect_phi(
                    &g,
                    carrier,
                    &mut phi,
                    dt,
                    2.0,
                    step % 2 == 0,
                );
            }
            let change: f64 = (&phi - &phi0).iter().map(|d| d.abs()).sum();
            (change, (phi.sum() - phi0.sum()).abs())
        };
        let (worn, lost_mixture) = advance(&flow);
        let (kept, lost_solid) = advance(&adv);
        // Both conserve phi to round-off (the carrier is divergence-free too).
        assert!(
            lost_mixture < 1e-9 && lost_solid < 1e-9,
            "{lost_mixture} {lost_solid}"
        );
        // The mixture velocity moves solid along the surface (31 cells' worth of phi changes
        // here); the carrier leaves the disc in place to round-off: this disc has no cell with a
        // trace of solid (under INTERFACE_SOLID), the only ones the carrier may still move.
        assert!(worn > 1.0, "{worn}");
        assert!(kept < 1e-9, "kept {kept} worn {worn}");
    }
}
