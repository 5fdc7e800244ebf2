//! The time step's control: the speeds that bound it, the Courant limits, the cap once the flow
//! has settled, and the limits of retakes and retries.

use super::*;

/// The flow counts as settled, and the automatic dt may grow to `time.dt_max_settled`, once q
/// has changed by less than this fraction over the last window of 2 mu / G.
pub(super) const SETTLED_CHANGE: f64 = 0.01;

/// A retry is refused below this fraction of the largest step (mu / G or the fixed dt).
pub(super) const MIN_DT_FRACTION: f64 = 1e-6;

/// A step whose own flow moved the interface (or the shape) more than this many times the bound
/// its dt was read from is taken again: up to it, a step without sub-steps at the default cfl
/// 0.25 stays within THINC's Courant bound 1/2 (1.5 is also the most the automatic step grows
/// from one step to the next). The first step from rest at beta = 3 on the soft
/// channel was 4.7 times its own flow's bound on 64 cells: it scarred the throat's surface, and
/// on 128 cells at beta = 2 the half-cylinders shed two fragments (docs/notebook/2026-12-24-soft-solids.md "The time step").
pub(super) const RETAKE: f64 = 1.5;

/// Retakes of one step at most: a flow that keeps outrunning its step is then taken as it comes.
pub(super) const MAX_RETAKES: usize = 3;

/// With transport sub-steps, cells with at least this much solid are the solid's shape, whose
/// motion bounds the flow's dt: the band's outer fringe, where the carrier is fast and the stress
/// weight small, is left to the sub-steps.
pub(super) const SHAPE_SOLID: f64 = 0.1;

/// The speeds that bound dt.
#[derive(Clone, Copy)]
pub(super) struct Speeds {
    /// Largest speed on the faces between two solid-interior cells.
    pub(super) body: f64,
    /// Largest face speed next to a cell with at least `SHAPE_SOLID` of solid.
    pub(super) shape: f64,
    /// Largest face speed next to a cell with at least `transport::INTERFACE_SOLID` of solid.
    pub(super) interface: f64,
    /// Largest face speed next to a cell with a trace of solid (`transport::COURANT_TRACE` up to
    /// `INTERFACE_SOLID`).
    pub(super) trace: f64,
}

/// The speeds over the cell rows `rows`.
pub(super) fn speeds(
    grid: &MacGrid,
    flow: &Flow,
    solid: &Array2<f64>,
    rows: Range<usize>,
) -> Speeds {
    let mut out = Speeds {
        body: 0.0,
        shape: 0.0,
        interface: 0.0,
        trace: 0.0,
    };
    for j in rows {
        for i in 0..grid.nx {
            let s = solid[[i, j]];
            if s <= transport::COURANT_TRACE {
                continue;
            }
            let vn = grid.north(j).map_or(0.0, |jn| flow.v[[i, jn]]);
            let (ue, uw, vs) = (flow.u[[grid.east(i), j]], flow.u[[i, j]], flow.v[[i, j]]);
            let face = ue.abs().max(uw.abs()).max(vs.abs()).max(vn.abs());
            if s >= SHAPE_SOLID {
                out.shape = out.shape.max(face);
            }
            if s >= transport::INTERFACE_SOLID {
                out.interface = out.interface.max(face);
            } else {
                out.trace = out.trace.max(face);
            }
            // The solid's own motion: the faces between two solid-interior cells. A centre
            // velocity of the outermost interior ring averages in a face on the band, which
            // carries the fluid's slip past the solid whether the solid moves or not.
            if s >= transport::INTERIOR {
                let east = grid.east(i);
                if solid[[east, j]] >= transport::INTERIOR {
                    out.body = out.body.max(ue.abs());
                }
                if let Some(jn) = grid
                    .north(j)
                    .filter(|&jn| solid[[i, jn]] >= transport::INTERIOR)
                {
                    out.body = out.body.max(flow.v[[i, jn]].abs());
                }
            }
        }
    }
    out
}

/// The solid interior's motion as the reference map sees it: the largest component of the
/// centre velocity over the cells with at least `transport::INTERIOR` of solid (the map is
/// whole on every rank). The map is carried by the centre velocity: a face velocity that
/// alternates from cell to cell, zero at every centre, moves no material.
pub(super) fn interior_centre_speed(grid: &MacGrid, flow: &Flow, solid: &Array2<f64>) -> f64 {
    let interior = solid
        .indexed_iter()
        .filter(|(_, &s)| s >= transport::INTERIOR);
    flow.fastest_centre(grid, interior.map(|(c, _)| c))
}

/// dt for which a face of speed `speed` carries `courant` cells.
pub(super) fn courant_limit(speed: f64, h: f64, courant: f64) -> f64 {
    if speed > 0.0 {
        courant * h / speed
    } else {
        f64::INFINITY
    }
}

/// The largest dt for which the interface moves at most `courant` cells and a trace at most one:
/// the bound of one transport step.
pub(super) fn motion_limit(speeds: &Speeds, h: f64, courant: f64) -> f64 {
    courant_limit(speeds.interface, h, courant).min(courant_limit(speeds.trace, h, 1.0))
}

/// The largest flow step: the transport's bound with one transport step per flow step, or with
/// `cuts.most` sub-steps, the solid's shape (`SHAPE_SOLID`) moving at most `cuts.shape_courant`
/// cells and the transport's bound `cuts.most` times over.
pub(super) fn flow_limit(speeds: &Speeds, h: f64, cuts: Substeps) -> f64 {
    let one = motion_limit(speeds, h, cuts.courant);
    if cuts.most == 1 {
        one
    } else {
        courant_limit(speeds.shape, h, cuts.shape_courant).min(cuts.most as f64 * one)
    }
}

/// The largest automatic step after the step of `last` (the rows `earlier` before it):
/// `dt_settled` once q has changed by less than `SETTLED_CHANGE` over the last `window`, else
/// `dt_max`.
pub(super) fn step_cap(
    earlier: &[HistoryRow],
    last: &HistoryRow,
    window: f64,
    dt_max: f64,
    dt_settled: f64,
) -> f64 {
    match window_change(earlier, last, window) {
        Some(c) if c < SETTLED_CHANGE => dt_settled,
        _ => dt_max,
    }
}

/// The run's time limits, from the scene (times in units of mu / G where the scene says so).
#[derive(Debug, Clone, Copy)]
pub(super) struct Limits {
    /// `time.max_time`.
    pub(super) max_time: f64,
    /// The largest step: `time.dt_max` ("auto") or the fixed `time.dt`.
    pub(super) dt_max: f64,
    /// The largest step once q has settled (`time.dt_max_settled`, else `dt_max`).
    pub(super) dt_settled: f64,
    /// The steady test's window, 2 mu / G.
    pub(super) window: f64,
    /// The smallest cell spacing.
    pub(super) h: f64,
}

impl Limits {
    pub(super) fn of(scene: &Scene, grid: &MacGrid, relax: f64) -> Self {
        let dt_max = match scene.time.dt {
            TimeStep::Fixed(dt) => dt,
            TimeStep::Auto => scene.time.dt_max.at(relax),
        };
        let dt_settled = match (scene.time.dt, scene.time.dt_max_settled) {
            (TimeStep::Auto, Some(m)) => m.at(relax),
            _ => dt_max,
        };
        Limits {
            max_time: scene.time.max_time.at(relax),
            dt_max,
            dt_settled,
            window: 2.0 * relax,
            h: grid.dx.min(grid.dy),
        }
    }
}

/// How a step's transport is cut (`Substeps`): the reference map is carried in one step, which
/// its transport's bound then limits.
pub(super) fn substeps_of(scene: &Scene) -> Substeps {
    let courant = match scene.time.dt {
        TimeStep::Auto => scene.time.cfl,
        TimeStep::Fixed(_) => 0.45,
    };
    Substeps {
        most: match scene.solid.band {
            BandTreatment::ReferenceMap => 1,
            _ => scene.time.transport_substeps,
        },
        courant,
        shape_courant: scene.time.shape_cfl.unwrap_or(courant),
    }
}

/// How fast the ceiling a failed step leaves on the automatic dt rises, per step taken: a step
/// that failed at dt and was retried shorter caps the steps after it at half that dt, a cap that
/// grows back to the failed dt over about 35 steps. Without it dt grows by 1.5 per step back to
/// the length that failed, and fails again within a few steps (docs/numerics.md, "Soft solids").
pub(super) const CEILING_GROWTH: f64 = 1.02;

/// The ceiling on the automatic dt after the step of `row`: half its failed length after a
/// retried step (`row.dt` is the length taken, a quarter of the last that failed), raised by
/// `CEILING_GROWTH` after a step taken at once, gone once it passes `largest`, the largest step
/// the run may take (`dt_max`, or `dt_max_settled` when larger).
pub(super) fn ceiling_after(
    ceiling: Option<f64>,
    row: &HistoryRow,
    retried: bool,
    largest: f64,
) -> Option<f64> {
    let next = if retried {
        Some(2.0 * row.dt)
    } else {
        ceiling.map(|c| c * CEILING_GROWTH)
    };
    next.filter(|&c| c < largest)
}

/// The next step after the step of `row` (the rows `history` before it), bound by its flow's
/// motion `by_motion`: automatic, at most the cap (`step_cap`), the ceiling a failed step left
/// (`ceiling_after`) and 1.5 times the last; fixed, the scene's dt, or twice the last after a
/// retry (growing back to it).
pub(super) fn next_dt(
    scene: &Scene,
    limits: &Limits,
    history: &[HistoryRow],
    row: &HistoryRow,
    by_motion: f64,
    (retried, ceiling): (bool, Option<f64>),
) -> f64 {
    let last = row.dt;
    if scene.time.dt == TimeStep::Auto {
        let cap = step_cap(
            history,
            row,
            limits.window,
            limits.dt_max,
            limits.dt_settled,
        );
        cap.min(by_motion)
            .min(1.5 * last)
            .min(ceiling.unwrap_or(f64::INFINITY))
    } else {
        limits
            .dt_max
            .min(by_motion)
            .min(if retried { last * 2.0 } else { limits.dt_max })
    }
}
