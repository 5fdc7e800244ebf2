//! Carry the solids: B and phi (the paper's shared transport) over one flow step, in sub-steps
//! of the transport's bound, on the whole grid or on this rank's slab.

use super::*;

/// The velocity that carries phi (`solid.interface_velocity`): the flow itself, or built from it
/// (on a slab, from the whole grid's streamfunction `stream`).
pub(super) fn phi_carrier<'f>(
    scene: &Scene,
    grid: &MacGrid,
    flow: &'f Flow,
    solid: &Array2<f64>,
    stream: Option<&Streamfunction>,
) -> Cow<'f, Flow> {
    match (scene.solid.interface_velocity, stream) {
        (InterfaceVelocity::Solid, None) => {
            Cow::Owned(interface::interface_velocity(grid, flow, solid))
        }
        (InterfaceVelocity::Solid, Some(stream)) => Cow::Owned(interface::interface_velocity_from(
            grid, flow, solid, stream,
        )),
        (InterfaceVelocity::Mixture, _) => Cow::Borrowed(flow),
    }
}

/// B and phi carried over one (sub-)step by `flow` (B stretched and advected, phi advected by
/// `carrier`), and with `extend` the band's B extended from the solid. The extension is run
/// once per flow step, after its last sub-step: run after each of 16 sub-steps it let B's
/// smallest eigenvalue in the soft channel at beta = 3 fall from 0.09 to 0.006 in six steps.
#[allow(clippy::too_many_arguments)]
pub(super) fn carry(
    scene: &Scene,
    grid: &MacGrid,
    flow: &Flow,
    carrier: &Flow,
    b: &BField,
    phi: &Array2<f64>,
    solid: &Array2<f64>,
    dt: f64,
    x_first: bool,
    extend: bool,
) -> (Array2<f64>, BField) {
    let mut b = b.clone();
    transport::advance_b(grid, flow, &mut b, solid, dt, scene.solid.b_reset_below);
    let mut phi = phi.clone();
    transport::advect_phi(grid, carrier, &mut phi, dt, 2.0, x_first);
    if extend && scene.solid.band == BandTreatment::Extrapolate {
        let new_solid = phi.mapv(|p| 1.0 - p);
        transport::extrapolate_band(grid, &mut b, &new_solid, scene.solid.b_reset_below, 3);
    }
    (phi, b)
}

/// How a step's transport is cut into sub-steps.
#[derive(Debug, Clone, Copy)]
pub(super) struct Substeps {
    /// At most this many per step (`time.transport_substeps`); 1 carries B and phi in one go.
    pub(super) most: usize,
    /// The interface's Courant number per sub-step (a trace's is 1).
    pub(super) courant: f64,
    /// With sub-steps: the solid shape's Courant number per flow step (`time.shape_cfl`).
    pub(super) shape_courant: f64,
}

/// The next sub-step out of `left` of the step: the rest cut into equal parts that keep
/// `speeds` within the transport's bound, and whether it is the last.
pub(super) fn next_substep(left: f64, speeds: &Speeds, h: f64, cuts: Substeps) -> (f64, bool) {
    let parts = (left / motion_limit(speeds, h, cuts.courant)).ceil();
    if parts <= 1.0 {
        (left, true)
    } else {
        (left / parts, false)
    }
}

/// This rank's part of the grid for the updates that need no solve: the slab's window, with the
/// whole grid's streamfunction on its rows, or the whole grid; `flow` is the part's.
pub(super) struct Part<'a> {
    pub(super) grid: &'a MacGrid,
    pub(super) window: Option<(&'a Decomposition, Streamfunction)>,
    pub(super) flow: &'a Flow,
}

impl<'a> Part<'a> {
    /// Collective on a slab.
    pub(super) fn new(
        grid: &'a MacGrid,
        slab: Option<&'a Decomposition>,
        flow: &'a Flow,
    ) -> Result<Self> {
        let window = match slab {
            Some(d) => Some((d, d.stream(flow)?)),
            None => None,
        };
        Ok(Part { grid, window, flow })
    }

    /// The grid the part's fields live on.
    pub(super) fn grid(&self) -> &MacGrid {
        self.window
            .as_ref()
            .map_or(self.grid, |(d, ..)| &d.slab.grid)
    }

    /// The flow on the part.
    pub(super) fn flow(&self) -> &Flow {
        self.flow
    }

    /// The velocity that carries phi on the part, for its solid fraction `solid`.
    pub(super) fn carrier<'s>(&'s self, scene: &Scene, solid: &Array2<f64>) -> Cow<'s, Flow> {
        let stream = self.window.as_ref().map(|(_, st)| st);
        phi_carrier(scene, self.grid(), self.flow(), solid, stream)
    }

    /// The speeds of `carrier` on this rank's own rows, the largest over the ranks on a slab
    /// (collective).
    pub(super) fn speeds(&self, carrier: &Flow, solid: &Array2<f64>) -> Result<Speeds> {
        speeds_over_ranks(
            self.grid,
            self.window.as_ref().map(|(d, _)| *d),
            carrier,
            solid,
        )
    }

    /// The part's phi and B with their halo rows from the ranks that own them (on a slab,
    /// collective; on the whole grid as they are).
    pub(super) fn exchange(
        &self,
        mut phi: Array2<f64>,
        mut b: BField,
    ) -> Result<(Array2<f64>, BField)> {
        if let Some((d, ..)) = &self.window {
            let mut cells = vec![&mut phi, &mut b.xx, &mut b.xy, &mut b.yy];
            let mut nodes: Vec<&mut Array2<f64>> = b.node_xy.iter_mut().collect();
            if let Some(h) = b.interior.as_mut() {
                cells.push(&mut h.cells);
                nodes.push(&mut h.nodes);
            }
            d.exchange(&mut cells, &mut nodes)?;
        }
        Ok((phi, b))
    }
}

/// B and phi carried over one step by `flow`, in sub-steps of the transport's bound when
/// `cuts.most` > 1 (the flow held): on this rank's slab (`phi`, `b` and the result its window),
/// the halo rows exchanged after each sub-step (collective), or on the whole grid. Also the
/// number of sub-steps.
#[allow(clippy::too_many_arguments)]
pub(super) fn carry_shared(
    scene: &Scene,
    grid: &MacGrid,
    slab: Option<&Decomposition>,
    flow: &Flow,
    b: &BField,
    phi: &Array2<f64>,
    dt: f64,
    x_first: bool,
    cuts: Substeps,
) -> Result<(Array2<f64>, BField, usize)> {
    let h = grid.dx.min(grid.dy);
    // The flow, its window and the whole grid's streamfunction are the same for every sub-step.
    let part = Part::new(grid, slab, flow)?;
    let (mut part_phi, mut part_b) = (Cow::Borrowed(phi), Cow::Borrowed(b));
    let (mut left, mut taken) = (dt, 0usize);
    loop {
        let solid = part_phi.mapv(|p| 1.0 - p);
        let carrier = part.carrier(scene, &solid);
        let (sub, last) = if cuts.most == 1 {
            (left, true)
        } else {
            next_substep(left, &part.speeds(&carrier, &solid)?, h, cuts)
        };
        let sweep_x = x_first == taken.is_multiple_of(2);
        let (p, bb) = carry(
            scene,
            part.grid(),
            part.flow(),
            &carrier,
            &part_b,
            &part_phi,
            &solid,
            sub,
            sweep_x,
            last,
        );
        taken += 1;
        left -= sub;
        let (p, bb) = part.exchange(p, bb)?;
        if last {
            return Ok((p, bb, taken));
        }
        (part_phi, part_b) = (Cow::Owned(p), Cow::Owned(bb));
        if taken >= 2 * cuts.most {
            return Err(Error::numerical(
                Failure::TransportOutran,
                format!(
                    "the transport needed more than {} sub-steps (time.transport_substeps = {}): \
                     the flow has sped up within the step",
                    2 * cuts.most,
                    cuts.most
                ),
            ));
        }
    }
}
