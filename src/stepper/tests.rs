use super::*;
use crate::geometry::{solid_fraction, Stagger};

/// The soft 8 x 9 bed at 20 cells per D (160 x 180 cells) with its cylinders smeared over a
/// cell and a divergence-free flow through and around them (from a streamfunction that is
/// constant on the walls), B stretched where there is solid: a state with an interface
/// everywhere the band's extension and phi's sweeps can reach a slab's edge.
fn bed_state() -> (Scene, MacGrid, Flow, BField, Array2<f64>) {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/bed_8x9.toml");
    let sets = vec!["lattice.cells_per_diameter=20".to_string()];
    let scene = crate::scene::load(Some(std::path::Path::new(path)), &sets)
        .unwrap()
        .scene;
    let grid = scene.grid();
    let solid = solid_fraction(&grid, &scene.cylinders, Stagger::Cell);
    let phi = solid.mapv(|s| 1.0 - s);
    let (lx, ly) = (grid.lx, grid.ly);
    let psi = |x: f64, y: f64| {
        let walls = (y * (ly - y) / (ly * ly)).powi(2);
        walls * (1.0 + 0.5 * (2.0 * std::f64::consts::PI * x / lx).sin() + 3.0 * y / ly)
    };
    let flow = Flow::from_streamfunction(&grid, psi);
    let mut b = BField::identity(&grid);
    for ((i, j), &s) in solid.indexed_iter() {
        let a = 1.0 + 0.2 * s * ((i + 2 * j) as f64 * 0.1).sin();
        b.xx[[i, j]] = a;
        b.yy[[i, j]] = 1.0 / a;
    }
    if let Some(node) = b.node_xy.as_mut() {
        for ((i, j), v) in node.indexed_iter_mut() {
            *v = 0.05 * ((3 * i + j) as f64 * 0.07).cos();
        }
    }
    b.sync_centres(&grid);
    (scene, grid, flow, b, phi)
}

/// A history row at time t with flux q and solid speed `speed`, the rest at rest values.
fn history_row(t: f64, q: f64, speed: f64) -> HistoryRow {
    HistoryRow {
        step: 0,
        t,
        dt: 1.0,
        darcy_flux: q,
        max_solid_speed: speed,
        min_eig_b: 1.0,
        det_b_min: 1.0,
        det_b_max: 1.0,
        elastic_energy: 0.0,
        ksp_iterations: 1,
        transport_substeps: 1,
        wall_seconds: 0.0,
        interior_changes: 0,
        min_surface_stretch: None,
        map_folds: 0,
    }
}

#[test]
fn longer_steps_only_once_q_has_settled_over_a_window() {
    let row = |t: f64, q: f64| history_row(t, q, 0.0);
    let earlier = [row(1.0, 1.10), row(2.0, 1.05), row(3.0, 1.02)];
    // q changed by 5% over the last window of 2: dt_max.
    assert_eq!(step_cap(&earlier, &row(4.0, 1.0), 2.0, 1.0, 2.0), 1.0);
    // By 0.5% over it: the settled cap.
    assert_eq!(step_cap(&earlier, &row(4.0, 1.055), 2.0, 1.0, 2.0), 2.0);
    // A history shorter than the window: dt_max.
    assert_eq!(step_cap(&earlier, &row(2.5, 1.05), 2.0, 1.0, 2.0), 1.0);
}

#[test]
fn the_steady_test_reads_two_windows_and_the_solid_speed_and_says_which_fails() {
    let row = history_row;
    // Windows of 2; porosity 0.5, so the interstitial speed is 2 q = 2.
    let mut history = vec![
        row(1.0, 1.0003, 0.0),
        row(2.0, 1.0001, 0.0),
        row(3.0, 1.00005, 0.0),
    ];
    // t = 3 spans less than two windows.
    assert_eq!(Steadiness::of(&history, 2.0, 0.5), None);
    // At t = 4 no row is at or before t = 0.
    history.push(row(4.0, 1.0, 1e-4));
    assert_eq!(Steadiness::of(&history, 2.0, 0.5), None);
    history.insert(0, row(0.0, 1.0004, 0.0));
    // Crossings in the steps after t = 2 count (3 and 4), the one at t = 2 does not.
    for (k, n) in [(2, 5), (3, 1), (4, 2)] {
        history[k].interior_changes = n;
    }
    let st = Steadiness::of(&history, 2.0, 0.5).expect("two windows");
    assert_eq!(st.interior_changes, 3);
    // q at t = 4 and at the last rows at or before t = 2 and t = 0.
    assert_eq!((st.q, st.q1, st.q2), (1.0, 1.0001, 1.0004));
    let (recent, older) = st.changes();
    assert!((recent - 1e-4).abs() < 1e-12 && (older - 3e-4).abs() < 1e-12);
    assert!((st.solid_speed_ratio() - 5e-5).abs() < 1e-18);
    // The older window changed by 3e-4: q is not steady at 1e-4, the solid is at rest.
    assert!(!st.q_steady(1e-4) && st.solid_at_rest(1e-4) && !st.steady(1e-4));
    assert!(st.steady(4e-4));
    // A solid at 5e-5 of the interstitial speed is not at rest at 1e-5.
    assert!(!st.solid_at_rest(1e-5));
    assert_eq!(
        st.describe(1e-4),
        "q changed by 1.00e-4 over the last 2 mu/G and 3.00e-4 over the 2 before \
         (steady_tol 1e-4: not met), the solid interior moves at 5.00e-5 of \
         the interstitial speed (at most 1e-4: met); 3 cells and nodes joined or left the \
         solid interior over the last 2 mu/G"
    );
}

#[test]
fn a_run_may_store_the_drives_work_since_its_start_and_its_tethers_energy_but_not_more() {
    // From step 10 at energy 2 with tethers holding 0.5: q = 1 over dt = 1 at a drive of 2 is a
    // work of 2 per step, a flux against the drive takes it back.
    let mut b = EnergyBudget::new(10, 2.0, 0.5, 1.0);
    b.add_step(2.0, 1.0, 1.0);
    // A gain E - 2 up to the work 2, the tethers' 0.5 and a tenth of E: E up to 5.
    assert!(b.check(4.999, 1.0).is_ok());
    assert!(b.check(5.001, 1.0).is_err());
    // q from 1 to -1 (a mean of 0), then -1: the work is back to 0, and E may reach 2.5 / 0.9.
    b.add_step(2.0, -1.0, 1.0);
    b.add_step(2.0, -1.0, 1.0);
    assert!(b.check(2.77, 1.0).is_ok());
    let e = b.check(2.79, 1.0).unwrap_err();
    assert_eq!(e.failure(), Some(Failure::EnergyBudget));
    assert!(e.to_string().contains("since step 10"), "{e}");
}

#[test]
fn a_step_may_store_the_drives_work_but_not_more() {
    // Up to the work plus a tenth of the energy at the start.
    assert!(within_energy_budget(1.9, 1.0, 10.0, 20.0, 0.5).is_ok());
    assert!(within_energy_budget(-3.0, 0.0, 10.0, 20.0, 0.5).is_ok());
    // Round-off of an energy that stays zero (no drive) is not a gain.
    assert!(within_energy_budget(1e-14, 0.0, 0.0, 10.0, 1.0).is_ok());
    let err = within_energy_budget(2.1, 1.0, 10.0, 20.0, 7.5e-4).unwrap_err();
    assert_eq!(err.failure(), Some(Failure::EnergyJump));
    let e = err.to_string();
    assert!(
        e.contains("more than the drive's work") && e.contains("7.50e-4"),
        "{e}"
    );
}

#[test]
fn b_that_is_not_finite_or_not_positive_definite_is_told_apart() {
    let grid = MacGrid::new(3, 2, 1.0, 1.0, crate::grid::YBoundary::Walls);
    let solid = grid.filled(1.0);
    let mut b = BField::identity(&grid);
    assert!(check_b(&b, &solid, 0.1, None).is_ok());
    b.xx[[1, 1]] = -0.5;
    let e = check_b(&b, &solid, 0.1, None).unwrap_err();
    assert_eq!(e.failure(), Some(Failure::NotPositiveDefinite), "{e}");
    assert!(e.to_string().contains("cell (1, 1)"), "{e}");
    // Where there is no solid, B may be anything finite.
    assert!(check_b(&b, &grid.zeros(), 0.1, None).is_ok());
    b.xy[[2, 0]] = f64::NAN;
    let e = check_b(&b, &grid.zeros(), 0.1, None).unwrap_err();
    assert_eq!(e.failure(), Some(Failure::NotFinite), "{e}");
    // Not a numerical failure: bad input.
    assert_eq!(Error::Usage("x".into()).failure(), None);
}

#[test]
fn the_solid_speed_is_taken_inside_the_solid_not_from_the_slip_past_it() {
    // A block of solid interior (columns 2-5, rows 2-5 of 8 x 8) at rest, a band column (6,
    // half solid) to its right, and the fluid crossing the band: u = 1 on the faces of column
    // 6, among them the faces between the block's last column and the band. Those cells'
    // centre speed is 0.5, but no face between two interior cells moves: the body speed is 0.
    let grid = MacGrid::new(8, 8, 1.0, 1.0, crate::grid::YBoundary::Walls);
    let mut solid = grid.zeros();
    for j in 2..6 {
        for i in 2..6 {
            solid[[i, j]] = 1.0;
        }
        solid[[6, j]] = 0.5;
    }
    let mut flow = Flow {
        u: grid.zeros(),
        v: grid.zeros(),
        p: grid.zeros(),
    };
    for j in 2..6 {
        flow.u[[6, j]] = 1.0;
        flow.u[[7, j]] = 1.0;
    }
    assert_eq!(flow.centre_velocity(&grid, 5, 3), (0.5, 0.0));
    let at_rest = speeds(&grid, &flow, &solid, 0..8);
    assert_eq!(at_rest.body, 0.0);
    // The band's faces still bound the interface's speed.
    assert_eq!(at_rest.interface, 1.0);
    // u-face (4, 3) lies between interior cells (3, 3) and (4, 3), v-face (3, 4) between
    // (3, 3) and (3, 4): caught; u-face (2, 3), between the fluid cell (1, 3) and (2, 3), is not.
    for (face, speed) in [((4, 3), 0.25), ((2, 3), 0.0)] {
        let mut moving = flow.clone();
        moving.u[face] = 0.25;
        assert_eq!(speeds(&grid, &moving, &solid, 0..8).body, speed);
    }
    let mut moving = flow.clone();
    moving.v[[3, 4]] = -0.125;
    assert_eq!(speeds(&grid, &moving, &solid, 0..8).body, 0.125);
}

#[test]
fn sub_steps_carry_phi_bounded_and_conserved_over_a_step_past_the_transport_bound() {
    let (scene, grid, flow, b, phi) = bed_state();
    let solid = phi.mapv(|p| 1.0 - p);
    let h = grid.dx.min(grid.dy);
    let cuts = Substeps {
        most: 16,
        courant: scene.time.cfl,
        shape_courant: 4.0 * scene.time.cfl,
    };
    let carrier = phi_carrier(&scene, &grid, &flow, &solid, None);
    let sp = speeds(&grid, &carrier, &solid, 0..grid.ny);
    let one = motion_limit(&sp, h, cuts.courant);
    // The flow's bound: the shape's motion, or 16 transport steps.
    let flow_dt = flow_limit(&sp, h, cuts);
    assert_eq!(
        flow_dt,
        (cuts.shape_courant * h / sp.shape).min(16.0 * one),
        "shape speed {:e}, transport bound {one:e}",
        sp.shape
    );
    assert_eq!(flow_limit(&sp, h, Substeps { most: 1, ..cuts }), one);
    let dt = 6.5 * one;
    let (phi_n, b_n, taken) =
        carry_shared(&scene, &grid, None, &flow, &b, &phi, dt, true, cuts).unwrap();
    assert!((7..=32).contains(&taken), "{taken} sub-steps");
    let (before, after) = (phi.sum(), phi_n.sum());
    assert!(
        (after - before).abs() <= 1e-12 * before,
        "phi summed {before:e} before, {after:e} after"
    );
    let (lo, hi) = phi_n
        .iter()
        .fold((1.0f64, 0.0f64), |(l, u), &p| (l.min(p), u.max(p)));
    assert!(lo >= -1e-12 && hi <= 1.0 + 1e-12, "phi in [{lo:e}, {hi}]");
    let moved = phi_n.iter().zip(phi.iter()).filter(|(a, b)| a != b).count();
    assert!(moved > 1000, "{moved} cells of phi changed");
    for ((i, j), &p) in phi_n.indexed_iter() {
        if 1.0 - p >= scene.solid.b_reset_below {
            let e = b_n.at(i, j).eigenvalues().0;
            assert!(e > 0.0, "B at ({i}, {j}): smallest eigenvalue {e:e}");
        }
    }
}

#[test]
fn a_slab_updates_its_rows_as_the_whole_grid_does() {
    let (scene, grid, flow, b, phi) = bed_state();
    let solid = phi.mapv(|p| 1.0 - p);
    let top = flow.u.iter().fold(0.0f64, |m, &u| m.max(u.abs()));
    let dt = 0.4 * grid.dx / top;
    // Three ranks: the middle one has a cut on either side.
    let owners = vec![0..50, 50..110, 110..grid.ny];
    let whole_carrier = phi_carrier(&scene, &grid, &flow, &solid, None);
    let whole_speeds = speeds(&grid, &whole_carrier, &solid, 0..grid.ny);
    let (mut largest_interface, mut largest_shape): (f64, f64) = (0.0, 0.0);
    for x_first in [true, false] {
        let (phi_w, b_w) = carry(
            &scene,
            &grid,
            &flow,
            &whole_carrier,
            &b,
            &phi,
            &solid,
            dt,
            x_first,
            true,
        );
        // The band's extension must have reached a slab's edge for the test to mean anything.
        let changed = phi_w.iter().zip(phi.iter()).filter(|(a, b)| a != b).count();
        assert!(changed > 1000, "{changed} cells of phi changed");
        // The slabs are cut here as each rank would cut its own; no collective is called.
        let comm = crate::petsc::Session::get().unwrap().comm();
        for (rank, own) in owners.iter().enumerate() {
            let sl = Slab::new(&grid, owners.clone(), rank, comm).unwrap();
            let stream = sl.stream(&Streamfunction::of(&grid, &flow));
            let (window_solid, window_flow) = (sl.cells(&solid), sl.flow(&flow));
            let carrier = phi_carrier(&scene, &sl.grid, &window_flow, &window_solid, Some(&stream));
            let (phi_s, b_s) = carry(
                &scene,
                &sl.grid,
                &window_flow,
                &carrier,
                &sl.b(&b),
                &sl.cells(&phi),
                &window_solid,
                dt,
                x_first,
                true,
            );
            let shift = sl.window.start;
            for j in own.clone() {
                for i in 0..grid.nx {
                    let (w, s) = ((i, j), (i, j - shift));
                    assert_eq!(phi_w[w].to_bits(), phi_s[s].to_bits(), "phi {w:?}");
                    assert_eq!(b_w.xx[w].to_bits(), b_s.xx[s].to_bits(), "Bxx {w:?}");
                    assert_eq!(b_w.xy[w].to_bits(), b_s.xy[s].to_bits(), "Bxy {w:?}");
                    assert_eq!(b_w.yy[w].to_bits(), b_s.yy[s].to_bits(), "Byy {w:?}");
                }
            }
            let (node_w, node_s) = (b_w.node_xy.as_ref(), b_s.node_xy.as_ref());
            let (node_w, node_s) = (node_w.unwrap(), node_s.unwrap());
            for j in sl.own_nodes(own) {
                for i in 0..grid.nx {
                    let (w, s) = ((i, j), (i, j - shift));
                    assert_eq!(node_w[w].to_bits(), node_s[s].to_bits(), "node {w:?}");
                }
            }
            // The interface's speeds on the own rows, for the next dt.
            let own_speeds = speeds(&sl.grid, &carrier, &window_solid, sl.own_in_window());
            largest_interface = largest_interface.max(own_speeds.interface);
            largest_shape = largest_shape.max(own_speeds.shape);
        }
    }
    assert_eq!(largest_interface, whole_speeds.interface);
    assert_eq!(largest_shape, whole_speeds.shape);
}

#[test]
fn a_failed_step_caps_the_automatic_dt_at_half_its_length_and_the_cap_rises_slowly() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/soft_cylinder.toml");
    let scene = crate::scene::load(Some(std::path::Path::new(path)), &[])
        .unwrap()
        .scene;
    let limits = Limits::of(&scene, &scene.grid(), 1.0);
    // A step that failed at dt = 0.4 and was taken at 0.1: the steps after it at most 0.2.
    let row = HistoryRow {
        dt: 0.1,
        ..history_row(1.0, 1.0, 0.0)
    };
    let ceiling = dt::ceiling_after(None, &row, true, limits.dt_max);
    assert_eq!(ceiling, Some(0.2));
    let after = |c| next_dt(&scene, &limits, &[], &row, f64::INFINITY, (false, c));
    assert!(
        (after(ceiling) - 0.15).abs() < 1e-15,
        "below the cap the 1.5 growth holds"
    );
    let long = HistoryRow { dt: 0.2, ..row };
    let next = next_dt(&scene, &limits, &[], &long, f64::INFINITY, (false, ceiling));
    assert_eq!(next, 0.2, "held at half the failed step, not 1.5 x 0.2");
    // Steps taken at once raise it by CEILING_GROWTH each, until it passes dt_max and goes.
    let raised = dt::ceiling_after(ceiling, &long, false, limits.dt_max);
    assert_eq!(raised, Some(0.2 * dt::CEILING_GROWTH));
    assert_eq!(
        dt::ceiling_after(Some(limits.dt_max), &long, false, limits.dt_max),
        None
    );
    // Without a failure there is none.
    assert_eq!(dt::ceiling_after(None, &long, false, limits.dt_max), None);
}
