//! The step's Stokes-type operator: the scene's fixed parts (grid, cores, drive) and the
//! coefficients of each step (viscosity, mass, drag, the stress increment), and the explicit half
//! of what is taken implicitly.

use super::*;

/// Adds (A_main - A_mu) u^n, the explicit half of the elastic viscosity (and, with inertia, the
/// old-time mass term), to the forces `f` (whole-grid fields), on the velocity rows this rank
/// holds: `main` and `a_mu` are this rank's rows of the explicit operator and of the fluid's
/// alone (None: nothing to take off), from global row `first_row`, and only those rows of the
/// right-hand side are read. `flow` holds
/// the cell rows from `first_cell` on (the whole grid, or a slab's window, which holds every row
/// the rank's rows reach).
pub(super) fn add_explicit_viscosity(
    main: &SparseRows,
    a_mu: Option<&SparseRows>,
    first_row: usize,
    lay: &Layout,
    flow: &Flow,
    first_cell: usize,
    f: (&mut Array2<f64>, &mut Array2<f64>),
) {
    if let Some(a_mu) = a_mu {
        assert_eq!(
            main.rows(),
            a_mu.rows(),
            "both operators hold the same rows"
        );
    }
    let (nx, rows) = flow.u.dim();
    // x = (u, v, p = 0) of the flow's cells, the unknowns from those of cell row `first_cell` on.
    let mut x = Vec::with_capacity(3 * nx * rows);
    for j in 0..rows {
        for i in 0..nx {
            x.extend([flow.u[[i, j]], flow.v[[i, j]], 0.0]);
        }
    }
    let offset = lay.u(0, first_cell);
    let main_u = main.mul_window(&x, offset);
    let fluid_u = a_mu.map_or_else(|| vec![0.0; main_u.len()], |a| a.mul_window(&x, offset));
    let held = first_row..first_row + main.rows();
    let (fu, fv) = f;
    for j in first_cell..first_cell + rows {
        for i in 0..nx {
            for (row, force) in [(lay.u(i, j), &mut *fu), (lay.v(i, j), &mut *fv)] {
                if held.contains(&row) {
                    let k = row - first_row;
                    force[[i, j]] += main_u[k] - fluid_u[k];
                }
            }
        }
    }
}

/// The Stokes-type operator of a soft scene: grid, rigid cores and drive fixed, coefficients per step;
/// assembled for this rank's rows.
pub(super) struct Operator<'a> {
    pub(super) grid: &'a MacGrid,
    pub(super) part: Partition,
    pub(super) bodies: &'a RigidBodies<'a>,
    pub(super) body_force: [f64; 2],
    pub(super) mu: f64,
    /// The viscous form every rank assembles this step (None: from the viscosity, which is then
    /// whole); set by the step.
    pub(super) form: std::cell::Cell<Option<ViscousForm>>,
}

impl Operator<'_> {
    /// This rank's rows of A_mu, the viscous operator of the fluid alone (the stabilised step's
    /// explicit half is the rest of the step's operator); the rest of its system is not kept.
    pub(super) fn fluid_alone(&self) -> Result<SparseRows> {
        let fluid = self.grid.filled(self.mu);
        let coef = Coefficients {
            viscosity: &fluid,
            mass: 0.0,
            drag: None,
            anisotropic: None,
        };
        Ok(self.assemble(coef, None, None, false)?.system.matrix)
    }

    /// The step's problem: this scene's cores and drive with the given coefficients and forces.
    pub(super) fn problem<'p>(
        &'p self,
        coef: Coefficients<'p>,
        fu: Option<&'p Array2<f64>>,
        fv: Option<&'p Array2<f64>>,
    ) -> stokes::StokesProblem<'p> {
        let pb =
            self.bodies
                .stokes_problem(coef.viscosity, coef.mass, self.body_force, fu, fv, self.mu);
        stokes::StokesProblem {
            form: self.form.get(),
            penalty_u: coef.drag.map(|d| d.0),
            penalty_v: coef.drag.map(|d| d.1),
            anisotropic: coef.anisotropic,
            ..pb
        }
    }

    pub(super) fn assemble(
        &self,
        coef: Coefficients,
        fu: Option<&Array2<f64>>,
        fv: Option<&Array2<f64>>,
        with_pc: bool,
    ) -> Result<stokes::AssembledStokes> {
        stokes::assemble_part(&self.problem(coef, fu, fv), with_pc, &self.part)
    }

    /// Puts the right-hand side of the forces `fu`, `fv` into `system` (assembled with the same
    /// viscosity and mass).
    pub(super) fn refill_right_hand_side(
        &self,
        coef: Coefficients,
        fu: &Array2<f64>,
        fv: &Array2<f64>,
        system: &mut SaddlePointSystem,
    ) {
        stokes::refill_right_hand_side(&self.problem(coef, Some(fu), Some(fv)), system);
    }

    /// This rank's rows of the preconditioner's matrix (`stokes::preconditioner_part`).
    pub(super) fn preconditioner(&self, coef: Coefficients) -> Result<Option<SparseRows>> {
        stokes::preconditioner_part(&self.problem(coef, None, None), &self.part)
    }

    /// This rank's rows of the Darcy operator of permeability `permeability` (`stokes::darcy_part`).
    pub(super) fn darcy(&self, coef: Coefficients, permeability: f64) -> Result<SparseRows> {
        stokes::darcy_part(&self.problem(coef, None, None), &self.part, permeability)
    }
}

/// The step operator's coefficients: the viscosity at cell centres, rho / dt (0 without
/// inertia), the drag at the x- and y-faces (the tether's, src/physics/tether.rs), and the
/// stress increment's anisotropic viscosity (`solid::stress_increment`).
#[derive(Clone, Copy)]
pub(super) struct Coefficients<'a> {
    pub(super) viscosity: &'a Array2<f64>,
    pub(super) mass: f64,
    pub(super) drag: Option<(&'a Array2<f64>, &'a Array2<f64>)>,
    pub(super) anisotropic: Option<stokes::Anisotropic<'a>>,
}

/// The options-database flag that gives the Schur preconditioner's second part a Darcy operator.
pub const DARCY_OPTION: &str = "softbed_schur_darcy";

/// Says, on rank 0, that the options ask for the Darcy part while the Schur preconditioner of
/// the solve with options prefix `prefix` cannot take it.
pub fn warn_darcy_not_taken(prefix: &str) {
    if crate::petsc::rank() == 0 {
        eprintln!(
            "warning: -{prefix}{DARCY_OPTION} is set, but the Schur preconditioner is not composite \
             with two parts (-{prefix}fieldsplit_p_pc_type composite): the Darcy part is not used"
        );
    }
}

/// The permeability of the step operator, for the Darcy part of the Schur preconditioner: the
/// first step starts from rest with B = I, so its solve is the operator's response to the drive
/// alone, and k = mu q L / Delta P. Before that step (or without a drive), the Kozeny-Carman
/// estimate of the rigid cores `cores` (`geometry::kozeny_carman`), which the soft solid, at a
/// viscosity near the fluid's on that step, does not obstruct (on the soft 8 x 9 bed 31 h^2 at
/// 34 cells per D, against 27 h^2 measured); either raised for the area the cores close to the
/// Darcy operator (`stokes::darcy_operator_permeability`). None without cores.
pub(super) fn operator_permeability(
    history: &[HistoryRow],
    scene: &Scene,
    cores: &[Cylinder],
) -> Option<f64> {
    let measured = history.first().filter(|r| r.step == 1).map(|first| {
        scene.fluid.viscosity * first.darcy_flux * scene.domain.length / scene.drive.pressure_drop
    });
    let area = scene.domain.length * scene.domain.height;
    stokes::darcy_operator_permeability(measured, cores, area)
}

/// The step operator's viscosity: the fluid's plus, where there is solid, the elastic viscosity
/// s G dt lambda_max(B) of the stabilisation (added implicitly, its explicit half on the right).
pub(super) fn step_viscosity(
    grid: &MacGrid,
    solid: &Array2<f64>,
    b: &BField,
    mu: f64,
    g_mod: f64,
    dt: f64,
) -> Array2<f64> {
    let mut viscosity = grid.filled(mu);
    for ((i, j), v) in viscosity.indexed_iter_mut() {
        let s = solid[[i, j]];
        if s > 0.0 {
            *v += s * g_mod * dt * b.at(i, j).eigenvalues().1.max(1.0);
        }
    }
    viscosity
}
