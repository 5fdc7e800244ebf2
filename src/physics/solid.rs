//! Hyper-elastic solid stress in terms of the left Cauchy-Green tensor B (plane strain, B_zz = 1).
//!
//! Mooney-Rivlin: tau = 2 c1 B + 2 c2 (tr(B) B - B B), tr B = B_xx + B_yy + 1; c2 = 0 is
//! neo-Hookean with G = 2 c1 (paper: tau = G B). The isotropic part at rest, tau(I), is a pressure
//! and is subtracted, so the stress vanishes at rest. The small-strain shear modulus is 2 (c1 + c2).
//! In the one-continuum model the solid stress enters weighted by the solid fraction s = 1 - phi.

use crate::grid::MacGrid;
use ndarray::Array2;

/// A symmetric 2 x 2 tensor (xx, xy, yy).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sym2 {
    pub xx: f64,
    pub xy: f64,
    pub yy: f64,
}

impl Sym2 {
    pub const IDENTITY: Sym2 = Sym2 {
        xx: 1.0,
        xy: 0.0,
        yy: 1.0,
    };

    pub fn det(&self) -> f64 {
        self.xx * self.yy - self.xy * self.xy
    }

    /// Eigenvalues, smallest first.
    pub fn eigenvalues(&self) -> (f64, f64) {
        let m = 0.5 * (self.xx + self.yy);
        let r = (0.25 * (self.xx - self.yy).powi(2) + self.xy * self.xy).sqrt();
        (m - r, m + r)
    }

    /// B / sqrt(det B): the nearest tensor with det B = 1, which an incompressible solid keeps in
    /// the continuum (upwind mixing of unlike tensors raises det B above 1).
    pub fn isochoric(&self) -> Sym2 {
        let d = self.det();
        if d > 0.0 {
            let s = 1.0 / d.sqrt();
            Sym2 {
                xx: self.xx * s,
                xy: self.xy * s,
                yy: self.yy * s,
            }
        } else {
            *self
        }
    }

    /// F B F^T for a general 2 x 2 F = [[a, b], [c, d]]: symmetric positive definite whenever B is
    /// and F is invertible.
    pub fn push_forward(&self, f: [[f64; 2]; 2]) -> Sym2 {
        let [[a, b], [c, d]] = f;
        // M = F B
        let m00 = a * self.xx + b * self.xy;
        let m01 = a * self.xy + b * self.yy;
        let m10 = c * self.xx + d * self.xy;
        let m11 = c * self.xy + d * self.yy;
        Sym2 {
            xx: m00 * a + m01 * b,
            xy: m00 * c + m01 * d,
            yy: m10 * c + m11 * d,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Constitutive {
    MooneyRivlin { c1: f64, c2: f64 },
}

impl Constitutive {
    pub fn neo_hookean(shear_modulus: f64) -> Self {
        Constitutive::MooneyRivlin {
            c1: 0.5 * shear_modulus,
            c2: 0.0,
        }
    }

    /// Small-strain shear modulus G = 2 (c1 + c2).
    pub fn shear_modulus(&self) -> f64 {
        match *self {
            Constitutive::MooneyRivlin { c1, c2 } => 2.0 * (c1 + c2),
        }
    }

    /// Extra stress tau(B) - tau(I).
    pub fn stress(&self, b: Sym2) -> Sym2 {
        match *self {
            Constitutive::MooneyRivlin { c1, c2 } => {
                let tr = b.xx + b.yy + 1.0;
                // B B for symmetric B.
                let bb = Sym2 {
                    xx: b.xx * b.xx + b.xy * b.xy,
                    xy: b.xy * (b.xx + b.yy),
                    yy: b.xy * b.xy + b.yy * b.yy,
                };
                let iso = 2.0 * c1 + 4.0 * c2; // tau(I) = (2 c1 + 2 c2 (3 - 1)) I
                Sym2 {
                    xx: 2.0 * c1 * b.xx + 2.0 * c2 * (tr * b.xx - bb.xx) - iso,
                    xy: 2.0 * c1 * b.xy + 2.0 * c2 * (tr * b.xy - bb.xy),
                    yy: 2.0 * c1 * b.yy + 2.0 * c2 * (tr * b.yy - bb.yy) - iso,
                }
            }
        }
    }

    /// Stored energy density W(B) (incompressible, plane strain): c1 (I1 - 3) + c2 (I2 - 3).
    pub fn energy(&self, b: Sym2) -> f64 {
        match *self {
            Constitutive::MooneyRivlin { c1, c2 } => {
                let i1 = b.xx + b.yy + 1.0;
                // I2 = (I1^2 - tr(B B)) / 2 with B_zz = 1.
                let trbb = b.xx * b.xx + 2.0 * b.xy * b.xy + b.yy * b.yy + 1.0;
                let i2 = 0.5 * (i1 * i1 - trbb);
                c1 * (i1 - 3.0) + c2 * (i2 - 3.0)
            }
        }
    }
}

/// The left Cauchy-Green tensor on the grid. The normal components live at cell centres; the
/// shear component, where `node_xy` holds it, at the nodes (cell corners), as the shear stress and
/// shear rate of the MAC grid do, and `xy` at a centre is then the mean of its four corners.
///
/// With the shear at the centres, its rate there is a mean of four node rates and its stress at a
/// node a mean of four cells: a velocity that alternates from one row of faces to the next then
/// strains nothing, so the solid yields to it like a fluid and creeps for as long as the run goes
/// (measured: k of the soft channel falls 3% from G t / mu = 20 to 100 at beta = 0.01, at any dt).
/// At the nodes, both differences are compact and the solid resists every mode.
#[derive(Debug, Clone)]
pub struct BField {
    pub xx: Array2<f64>,
    pub xy: Array2<f64>,
    pub yy: Array2<f64>,
    /// B_xy at node (i, j), the corner at (i dx, j dy), j in 0..=ny (row ny repeats row 0 when y is
    /// periodic). None: the shear lives at the centres (the reference map derives B there).
    pub node_xy: Option<Array2<f64>>,
    /// The cells and nodes that the band extension last took as solid interior (None before it
    /// first ran): the interior is held from one step to the next (src/physics/transport.rs
    /// `interior_of`).
    pub interior: Option<Interior>,
}

/// Which cells (`cells`, cell-shaped) and nodes (`nodes`, node-shaped) count as solid interior: 1
/// or 0, as numbers so that they travel with B's fields between ranks and into checkpoints.
#[derive(Debug, Clone, PartialEq)]
pub struct Interior {
    pub cells: Array2<f64>,
    pub nodes: Array2<f64>,
}

impl Interior {
    /// From the masks of interior cells and nodes.
    pub fn from_masks(cells: &Array2<bool>, nodes: &Array2<bool>) -> Self {
        let ones = |k: &Array2<bool>| k.mapv(|k| f64::from(u8::from(k)));
        Interior {
            cells: ones(cells),
            nodes: ones(nodes),
        }
    }
}

impl BField {
    /// B = I, with the shear at the nodes.
    pub fn identity(grid: &MacGrid) -> Self {
        BField {
            xx: grid.filled(1.0),
            xy: grid.zeros(),
            yy: grid.filled(1.0),
            node_xy: Some(Array2::zeros((grid.nx, grid.ny + 1))),
            interior: None,
        }
    }
    /// B = I, with the shear at the centres (the reference map derives B there).
    pub fn identity_centred(grid: &MacGrid) -> Self {
        BField {
            node_xy: None,
            ..BField::identity(grid)
        }
    }
    pub fn at(&self, i: usize, j: usize) -> Sym2 {
        Sym2 {
            xx: self.xx[[i, j]],
            xy: self.xy[[i, j]],
            yy: self.yy[[i, j]],
        }
    }
    pub fn set(&mut self, i: usize, j: usize, b: Sym2) {
        self.xx[[i, j]] = b.xx;
        self.xy[[i, j]] = b.xy;
        self.yy[[i, j]] = b.yy;
    }

    /// B at node (i, j): the shear stored there, the normal components averaged from the cells
    /// around it. None when the shear lives at the centres.
    pub fn at_node(&self, grid: &MacGrid, i: usize, j: usize) -> Option<Sym2> {
        self.node_xy.as_ref().map(|n| Sym2 {
            xx: grid.node_mean(&self.xx, i, j),
            xy: n[[i, j]],
            yy: grid.node_mean(&self.yy, i, j),
        })
    }

    /// Moves the shear to the nodes (each the mean of the cells around it), if it is not there.
    pub fn stagger(&mut self, grid: &MacGrid) {
        if self.node_xy.is_none() {
            let mut n = Array2::zeros((grid.nx, grid.ny + 1));
            for ((i, j), v) in n.indexed_iter_mut() {
                *v = grid.node_mean(&self.xy, i, j);
            }
            self.node_xy = Some(n);
        }
    }

    /// Sets the shear at the centres to the mean of the four corners, then restores det B = 1 at
    /// each centre by scaling its normal components (xx yy = 1 + xy^2), which keeps B symmetric
    /// positive definite wherever xx and yy are positive.
    pub fn sync_centres(&mut self, grid: &MacGrid) {
        let Some(n) = &self.node_xy else { return };
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let ie = grid.east(i);
                let xy = 0.25 * (n[[i, j]] + n[[ie, j]] + n[[i, j + 1]] + n[[ie, j + 1]]);
                let (xx, yy) = (self.xx[[i, j]], self.yy[[i, j]]);
                let a = if xx > 0.0 && yy > 0.0 {
                    ((1.0 + xy * xy) / (xx * yy)).sqrt()
                } else {
                    1.0
                };
                self.xx[[i, j]] = a * xx;
                self.yy[[i, j]] = a * yy;
                self.xy[[i, j]] = xy;
            }
        }
    }
}

/// The force density div(s tau) at x-faces and y-faces. Normal stresses live at cell centres. The
/// shear stress lives at nodes: s tau_xy of the node's own B when the shear is stored there (s the
/// mean solid fraction of the cells around the node), else the mean of the (s tau_xy) of the cells
/// around the node (two at a wall).
pub fn elastic_force(
    grid: &MacGrid,
    model: &Constitutive,
    solid: &Array2<f64>,
    b: &BField,
) -> (Array2<f64>, Array2<f64>) {
    let (nx, ny, dx, dy) = (grid.nx, grid.ny, grid.dx, grid.dy);
    let (mut sxx, mut sxy, mut syy) = (grid.zeros(), grid.zeros(), grid.zeros());
    for j in 0..ny {
        for i in 0..nx {
            let s = solid[[i, j]];
            if s > 0.0 {
                let t = model.stress(b.at(i, j));
                sxx[[i, j]] = s * t.xx;
                sxy[[i, j]] = s * t.xy;
                syy[[i, j]] = s * t.yy;
            }
        }
    }
    let mut shear = Array2::zeros((nx, ny + 1));
    for ((i, j), v) in shear.indexed_iter_mut() {
        *v = match b.at_node(grid, i, j) {
            Some(bn) => {
                let s = grid.node_mean(solid, i, j);
                if s > 0.0 {
                    s * model.stress(bn).xy
                } else {
                    0.0
                }
            }
            None => grid.node_mean(&sxy, i, j),
        };
    }
    let (mut fu, mut fv) = (grid.zeros(), grid.zeros());
    for j in 0..ny {
        for i in 0..nx {
            fu[[i, j]] = (sxx[[i, j]] - sxx[[grid.west(i), j]]) / dx
                + (shear[[i, j + 1]] - shear[[i, j]]) / dy;
            if let Some(js) = grid.south(j) {
                if !grid.v_on_wall(j) {
                    fv[[i, j]] = (syy[[i, j]] - syy[[i, js]]) / dy
                        + (shear[[grid.east(i), j]] - shear[[i, j]]) / dx;
                }
            }
        }
    }
    (fu, fv)
}

/// The elastic stress's increment over a step of length dt, taken on the step's new velocity
/// (`solid.stress_step = "linearised"`). tau = G (B - I) advances by
///
///   d tau = G dt (L B + B L^T),    L = grad u,
///
/// and with div u = 0, div(B L^T) holds only gradients of B: the force of the increment is
/// div(s G dt L B) to leading order, and its part with the diagonal of B is, on each velocity
/// component u_k, div(A grad u_k) with A = s G dt diag(B_xx, B_yy), a symmetric positive stencil
/// (`stokes::Anisotropic`). In simple shear it gives the exact shear stiffness G dt B_yy = G dt,
/// where an isotropic G dt lambda_max(B) is 1 + gamma^2 times too stiff. Mooney-Rivlin in plane
/// strain is neo-Hookean with G = 2 (c1 + c2) up to a pressure (tr(B) B - B B = B + det(B) I for
/// 2 x 2 B with B_zz = 1), so G is the model's shear modulus.
///
/// Outside the solid interior (solid fraction below `transport::INTERIOR`, at a cell; at a node,
/// at any of its cells) B is the interior's, extended or extrapolated, not its own flow's: there
/// the increment would be a viscosity that stays at steady state, so there it is taken back on
/// the old velocity (`band`), a pure stabilisation as in `"stabilised"`.
pub struct StressIncrement {
    /// A at the cells and nodes (node values the mean of the cells around).
    pub whole: AnisotropicFields,
    /// Its part outside the interior.
    pub band: AnisotropicFields,
}

/// The fields of a `stokes::Anisotropic`.
pub struct AnisotropicFields {
    pub cell_x: Array2<f64>,
    pub cell_y: Array2<f64>,
    pub node_x: Array2<f64>,
    pub node_y: Array2<f64>,
}

impl AnisotropicFields {
    pub fn view(&self) -> crate::physics::stokes::Anisotropic<'_> {
        crate::physics::stokes::Anisotropic {
            cell_x: &self.cell_x,
            cell_y: &self.cell_y,
            node_x: &self.node_x,
            node_y: &self.node_y,
        }
    }

    /// Each field through `cells` or `nodes` (a slab's embedding).
    pub fn map(
        &self,
        cells: impl Fn(&Array2<f64>) -> Array2<f64>,
        nodes: impl Fn(&Array2<f64>) -> Array2<f64>,
    ) -> Self {
        AnisotropicFields {
            cell_x: cells(&self.cell_x),
            cell_y: cells(&self.cell_y),
            node_x: nodes(&self.node_x),
            node_y: nodes(&self.node_y),
        }
    }

    /// These fields where `keep` is true (`cells` at the centres, `nodes` at the nodes), 0
    /// elsewhere.
    fn kept(&self, cells: &Array2<bool>, nodes: &Array2<bool>) -> Self {
        let only = |a: &Array2<f64>, k: &Array2<bool>| {
            ndarray::Zip::from(a)
                .and(k)
                .map_collect(|&a, &k| if k { a } else { 0.0 })
        };
        AnisotropicFields {
            cell_x: only(&self.cell_x, cells),
            cell_y: only(&self.cell_y, cells),
            node_x: only(&self.node_x, nodes),
            node_y: only(&self.node_y, nodes),
        }
    }
}

impl StressIncrement {
    pub fn new(
        grid: &MacGrid,
        solid: &Array2<f64>,
        b: &BField,
        shear_modulus: f64,
        dt: f64,
    ) -> Self {
        let (mut cell_x, mut cell_y) = (grid.zeros(), grid.zeros());
        for ((i, j), &s) in solid.indexed_iter() {
            if s > 0.0 {
                let eta = s * shear_modulus * dt;
                cell_x[[i, j]] = eta * b.xx[[i, j]];
                cell_y[[i, j]] = eta * b.yy[[i, j]];
            }
        }
        let whole = AnisotropicFields {
            node_x: grid.node_means(&cell_x),
            node_y: grid.node_means(&cell_y),
            cell_x,
            cell_y,
        };
        let outside = solid.mapv(|s| s < crate::physics::transport::INTERIOR);
        let outside_nodes = Array2::from_shape_fn((grid.nx, grid.ny + 1), |(i, j)| {
            grid.node_cells(i, j).any(|c| outside[c])
        });
        let band = whole.kept(&outside, &outside_nodes);
        StressIncrement { whole, band }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stress_vanishes_at_rest_and_neo_hookean_is_g_b() {
        let nh = Constitutive::neo_hookean(3.0);
        assert_eq!(
            nh.stress(Sym2::IDENTITY),
            Sym2 {
                xx: 0.0,
                xy: 0.0,
                yy: 0.0
            }
        );
        let b = Sym2 {
            xx: 1.3,
            xy: 0.2,
            yy: 0.8,
        };
        let t = nh.stress(b);
        assert!((t.xx - 3.0 * (1.3 - 1.0)).abs() < 1e-15 && (t.xy - 0.6).abs() < 1e-15);
        let mr = Constitutive::MooneyRivlin { c1: 0.4, c2: 0.1 };
        assert_eq!(
            mr.stress(Sym2::IDENTITY),
            Sym2 {
                xx: 0.0,
                xy: 0.0,
                yy: 0.0
            }
        );
        assert!((mr.shear_modulus() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn small_simple_shear_gives_the_shear_modulus() {
        // Simple shear gamma: B = [[1 + g^2, g], [g, 1]]; tau_xy = G g to first order.
        let g = 1e-6;
        let b = Sym2 {
            xx: 1.0 + g * g,
            xy: g,
            yy: 1.0,
        };
        for m in [
            Constitutive::neo_hookean(2.0),
            Constitutive::MooneyRivlin { c1: 0.7, c2: 0.3 },
        ] {
            let t = m.stress(b);
            assert!(
                (t.xy / g - m.shear_modulus()).abs() < 1e-5 * m.shear_modulus(),
                "{m:?}"
            );
        }
    }

    #[test]
    fn push_forward_keeps_spd_and_composes() {
        let b = Sym2 {
            xx: 2.0,
            xy: 0.7,
            yy: 0.5,
        };
        let f = [[1.0, 0.3], [-0.2, 0.9]];
        let c = b.push_forward(f);
        let (l0, _) = c.eigenvalues();
        assert!(l0 > 0.0);
        // det(F B F^T) = det(F)^2 det(B).
        let det_f: f64 = 0.9 + 0.06;
        assert!((c.det() - det_f * det_f * b.det()).abs() < 1e-14);
    }

    #[test]
    fn isochoric_projection_keeps_the_shape_and_makes_det_one() {
        let b = Sym2 {
            xx: 2.0,
            xy: 0.7,
            yy: 0.9,
        };
        let p = b.isochoric();
        assert!((p.det() - 1.0).abs() < 1e-14);
        assert!((p.xy / p.xx - b.xy / b.xx).abs() < 1e-14);
    }

    #[test]
    fn uniform_stress_exerts_no_force() {
        use crate::grid::YBoundary;
        let g = MacGrid::new(8, 6, 1.0, 1.0, YBoundary::Periodic);
        let mut b = BField::identity(&g);
        b.xx.fill(1.4);
        b.xy.fill(0.3);
        let (fu, fv) = elastic_force(&g, &Constitutive::neo_hookean(1.0), &g.filled(1.0), &b);
        assert!(fu.iter().chain(fv.iter()).all(|f| f.abs() < 1e-12));
    }
}
