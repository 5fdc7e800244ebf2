//! The verification cases on coarse grids (`softbed verify` runs them at full resolution). Each
//! check carries its own reference and tolerance; see src/verify/.

use softbed::petsc::Session;
use softbed::verify::{self, Level};

fn assert_all_pass(case: &str) {
    let session = Session::get().unwrap();
    let checks = verify::run(&session, &[case.to_string()], Level::Fast).unwrap();
    assert!(!checks.is_empty());
    for c in &checks {
        assert!(
            c.pass,
            "{}: {} = {:e}, reference {:e} ({}), error {:e} > {:e} ({})",
            c.case,
            c.quantity,
            c.value,
            c.reference,
            c.reference_source,
            c.rel_error,
            c.tolerance,
            c.tolerance_reason
        );
    }
}

#[test]
fn poiseuille_exact_on_the_grid_and_second_order() {
    assert_all_pass("poiseuille");
}

#[test]
fn lubrication_channel_error_falls_as_the_square_of_the_slope() {
    assert_all_pass("lubrication");
}

#[test]
fn rigid_cylinder_same_permeability_with_every_recipe() {
    assert_all_pass("rigid-cylinder");
}

#[test]
fn rigid_arrays_within_one_percent_of_published_permeabilities() {
    assert_all_pass("rigid-arrays");
}

#[test]
fn soft_cylinder_converges_in_dx_and_dt() {
    assert_all_pass("soft-cylinder");
}

#[test]
fn soft_channel_has_its_rigid_limit_and_opens_with_beta() {
    assert_all_pass("soft-channel");
}

#[test]
fn shear_layer_matches_the_exact_large_strain_state_at_wall_strains_up_to_20() {
    assert_all_pass("shear-layer");
}

#[test]
fn hard_soft_cases_end_as_documented() {
    assert_all_pass("stability");
}

#[test]
fn rigid_bed_same_permeability_with_the_bed_recipe_and_lu() {
    // The built-in default bed (8 x 9, 20 cells per D): the iterative bed recipe stops at relative
    // residual 1e-9; 1e-8 allows a factor 10 from residual to k.
    let session = Session::get().unwrap();
    let bed = softbed::scene::load(None, &[]).unwrap();
    let k = |recipe: &str| {
        softbed::steady::solve(
            &bed.scene,
            &session,
            &softbed::run::shipped_solver(&session, recipe).unwrap(),
        )
        .unwrap()
        .permeability
    };
    let (direct, iterative) = (k("lu.opts"), k("bed_schur.opts"));
    assert!(
        (iterative - direct).abs() <= 1e-8 * direct,
        "bed_schur {iterative:e} vs lu {direct:e}"
    );
}

#[test]
fn a_bed_shifted_by_one_lattice_period_has_the_same_permeability() {
    // The default bed at 20 cells per D: D is a whole number of cells, so a shift by D in x maps the
    // discrete problem onto itself; k must agree to the solver tolerance (rtol 1e-9, x10 to k).
    let session = Session::get().unwrap();
    let bed = softbed::scene::load(None, &[]).unwrap();
    let d = bed.scene.lattice.as_ref().unwrap().diameter;
    let mut shifted = bed.scene.clone();
    let lx = shifted.domain.length;
    for c in shifted.cylinders.iter_mut() {
        c.x = (c.x + d).rem_euclid(lx);
    }
    let setup = softbed::run::shipped_solver(&session, "bed_schur.opts").unwrap();
    let k0 = softbed::steady::solve(&bed.scene, &session, &setup)
        .unwrap()
        .permeability;
    let k1 = softbed::steady::solve(&shifted, &session, &setup)
        .unwrap()
        .permeability;
    assert!((k1 - k0).abs() <= 1e-8 * k0, "{k0:e} vs {k1:e}");
}
