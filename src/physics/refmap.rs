//! The reference map: each cell centre x carries the displacement d = x - xi of the material now
//! there from where it was at rest, xi. It is transported by D d / Dt = u (so D xi / Dt = 0), and
//! everything the solid needs is derived from it:
//!
//! - the interface: psi(x) = min over bodies of |xi(x) - c_k| - R_k, the level set of the rest
//!   shape pulled to the present one; the solid fraction is a linear ramp of psi / |grad psi|
//!   across the cell, s = clamp(1/2 - psi / (|grad psi| w), 0, 1), w = |n_x| dx + |n_y| dy;
//! - the strain: F^-1 = grad xi = I - grad d (central differences), B = F F^T, scaled to det 1.
//!   Material cells are those whose centre is inside a body. Along a grid line with one material
//!   neighbour and one not, the difference is one-sided toward the material one: the other holds
//!   d extrapolated into the fluid, which at a strongly compressed surface folds over itself
//!   (on the anchored cylinder at beta = 5 grad xi inverted there at G t / mu = 6.7, three cells
//!   from the surface). Where a gradient still inverts (a fold: a surface compressed past the
//!   creasing stretch folds at the grid's scale, which one displacement per cell cannot hold)
//!   the mean B of the material neighbours (the centres' mean B_xy at a node) stands in; the
//!   folded material cells and nodes are counted, and the step retried shorter if that avoids
//!   them (src/stepper/retry.rs; history.csv's `map_folds`);
//! - the bodies: each has a map of its own, bodies near each other on different sheets of the
//!   grid (`ReferenceMap`, `sheets_of`); contact between them is src/physics/contact.rs.
//!
//! Unlike B, d is smooth through the solid (it is continuous at the rigid core, where B jumps), so
//! its advection error cannot balance the stretching and let the solid creep; and the interface
//! moves with the solid's velocity: d in the fluid next to the solid is extrapolated from the solid
//! after every step (linearly, layer by layer), never transported by the fluid's shear.
//! Cells with no defined d (far in the fluid) hold NaN.

use crate::geometry::{Cylinder, Layer};
use crate::grid::{MacGrid, YBoundary};
use crate::physics::solid::{BField, Sym2};
use crate::physics::stokes::Flow;
use ndarray::Array2;

/// Layers of fluid cells next to the solid in which d is kept, by extrapolation.
const LAYERS: usize = 4;

/// How far (in cells) a centre must be past the surface for its cell to join or leave the
/// material cells.
const MASK_HYSTERESIS: f64 = 0.1;

/// The bodies' maps: one sheet for each set of bodies far enough apart that their maps never
/// meet (`Bodies::sheets`), so that each body has a map of its own.
#[derive(Debug, Clone)]
pub struct ReferenceMap {
    pub sheets: Vec<Sheet>,
}

/// The maps of the bodies on one sheet, held on one array of the grid.
#[derive(Debug, Clone)]
pub struct Sheet {
    pub dx: Array2<f64>,
    pub dy: Array2<f64>,
    /// Cells whose centre is in the solid. It grows only next to itself (the interface moves less
    /// than a cell per step), so extrapolated d far out in the fluid cannot make phantom solid.
    pub solid: Array2<bool>,
    /// The solid fraction of the sheet's bodies in every cell (`Sheet::derive_surface`).
    pub fraction: Array2<f64>,
    /// The distance from the sheet's surfaces, psi / |grad psi| (negative inside, NaN where d is
    /// undefined): what contact with another body measures (src/physics/contact.rs). Only
    /// derived with several sheets; with one, nothing reads it and it stays NaN.
    pub distance: Array2<f64>,
}

/// Whether each body has a map of its own (`solid.maps`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MapSharing {
    /// Bodies closer than `sheet_reach` on different sheets.
    PerBody,
    /// Every body on one sheet: where two bodies' bands meet, d is extrapolated from both.
    Shared,
}

/// The bodies of a soft scene: rest shapes and rigid cores, and the sheet that holds each one's
/// map.
pub struct Bodies<'a> {
    pub cylinders: &'a [Cylinder],
    pub layers: &'a [Layer],
    pub core_radius_fraction: f64,
    /// The cylinders by where their rest centres lie, so that a point looks at its neighbours'
    /// alone (the level set is taken at every cell, every step).
    bins: Option<Bins>,
    /// The sheet of each body, cylinders first, then layers (`sheets_of`).
    sheet_of: Vec<usize>,
    sheets: usize,
}

/// Square-ish bins tiling the domain, each at least as wide as the largest cylinder's diameter,
/// holding the cylinders whose centre lies in them: every cylinder whose centre a point lies
/// within a bin's width of is in the 3 x 3 bins around the point's.
struct Bins {
    /// The largest radius.
    largest: f64,
    nx: usize,
    ny: usize,
    hx: f64,
    hy: f64,
    /// Wraps along y too (else the walls clamp a point to the first or last row).
    periodic_y: bool,
    cylinders: Vec<Vec<usize>>,
}

impl Bins {
    /// None when the domain holds fewer than 3 bins along a direction (then every cylinder is a
    /// neighbour).
    fn new(grid: &MacGrid, cylinders: &[Cylinder]) -> Option<Self> {
        let largest = cylinders.iter().map(|c| c.radius).fold(0.0, f64::max);
        if largest <= 0.0 {
            return None;
        }
        let count = |l: f64| (l / (2.0 * largest)).floor() as usize;
        let (nx, ny) = (count(grid.lx), count(grid.ly));
        if nx < 3 || ny < 3 {
            return None;
        }
        let mut bins = Bins {
            largest,
            nx,
            ny,
            hx: grid.lx / nx as f64,
            hy: grid.ly / ny as f64,
            periodic_y: grid.y_boundary == YBoundary::Periodic,
            cylinders: vec![Vec::new(); nx * ny],
        };
        for (k, c) in cylinders.iter().enumerate() {
            let (bx, by) = bins.bin(c.x, c.y);
            bins.cylinders[by * nx + bx].push(k);
        }
        Some(bins)
    }

    fn bin(&self, x: f64, y: f64) -> (usize, usize) {
        let bx = (x / self.hx).floor() as i64;
        let by = (y / self.hy).floor() as i64;
        let by = if self.periodic_y {
            by.rem_euclid(self.ny as i64)
        } else {
            by.clamp(0, self.ny as i64 - 1)
        };
        (bx.rem_euclid(self.nx as i64) as usize, by as usize)
    }

    /// The cylinders in the 3 x 3 bins around (x, y).
    fn around(&self, x: f64, y: f64) -> impl Iterator<Item = usize> + '_ {
        let (bx, by) = self.bin(x, y);
        let rows = [-1i64, 0, 1].into_iter().filter_map(move |dy| {
            let r = by as i64 + dy;
            if self.periodic_y {
                Some(r.rem_euclid(self.ny as i64) as usize)
            } else {
                (0..self.ny as i64).contains(&r).then_some(r as usize)
            }
        });
        rows.flat_map(move |r| {
            [-1i64, 0, 1].into_iter().flat_map(move |dx| {
                let c = (bx as i64 + dx).rem_euclid(self.nx as i64) as usize;
                self.cylinders[r * self.nx + c].iter().copied()
            })
        })
    }

    /// The level below which a point's nearest surface is among its 3 x 3 bins' cylinders: one
    /// beyond them has its centre a bin's width away or more, its level at least that less the
    /// largest radius.
    fn reach(&self) -> f64 {
        self.hx.min(self.hy) - self.largest
    }
}

impl<'a> Bodies<'a> {
    /// The bodies, each with a map of its own (`MapSharing::PerBody`) or all on one
    /// (`MapSharing::Shared`).
    pub fn new(
        grid: &MacGrid,
        cylinders: &'a [Cylinder],
        layers: &'a [Layer],
        core_radius_fraction: f64,
        sharing: MapSharing,
    ) -> Self {
        let count = cylinders.len() + layers.len();
        let sheet_of = match sharing {
            MapSharing::PerBody => sheets_of(grid, cylinders, layers),
            MapSharing::Shared => vec![0; count],
        };
        Bodies {
            cylinders,
            layers,
            core_radius_fraction,
            bins: Bins::new(grid, cylinders),
            sheets: sheet_of.iter().map(|&g| g + 1).max().unwrap_or(1),
            sheet_of,
        }
    }

    /// How many sheets hold the bodies' maps.
    pub fn sheets(&self) -> usize {
        self.sheets
    }
}

/// Each body's sheet: bodies whose rest surfaces lie closer than `sheet_reach` take different
/// sheets (greedy colouring in the bodies' order), so that on one sheet no body's map and its
/// LAYERS of extrapolation meet another's while the two move by less than a radius and a cell
/// toward each other. The hexagonal beds take 3-4 sheets.
fn sheets_of(grid: &MacGrid, cylinders: &[Cylinder], layers: &[Layer]) -> Vec<usize> {
    let reach = sheet_reach(grid, cylinders);
    let periodic_y = grid.y_boundary == YBoundary::Periodic;
    let gap = |a: &Cylinder, b: &Cylinder| a.gap(b, grid.lx, grid.ly, periodic_y);
    let n = cylinders.len();
    let near = |a: usize, b: usize| match (a < n, b < n) {
        (true, true) => gap(&cylinders[a], &cylinders[b]) < reach,
        (true, false) => {
            let c = &cylinders[a];
            layers[b - n].level(c.y, grid.ly) - c.radius < reach
        }
        (false, true) => {
            let c = &cylinders[b];
            layers[a - n].level(c.y, grid.ly) - c.radius < reach
        }
        // Two layers face each other across the channel.
        (false, false) => true,
    };
    let mut sheet = Vec::with_capacity(n + layers.len());
    for k in 0..n + layers.len() {
        let taken: Vec<usize> = (0..k).filter(|&m| near(k, m)).map(|m| sheet[m]).collect();
        sheet.push((0..).find(|g| !taken.contains(g)).unwrap_or(0));
    }
    sheet
}

/// The surface gap below which two bodies take different sheets: the largest radius and twice
/// LAYERS + 1 cells (each body's extrapolated band, and a cell between).
fn sheet_reach(grid: &MacGrid, cylinders: &[Cylinder]) -> f64 {
    let largest = cylinders.iter().map(|c| c.radius).fold(0.0, f64::max);
    largest + 2.0 * (LAYERS + 1) as f64 * grid.dx.max(grid.dy)
}

impl Bodies<'_> {
    /// Signed distance-like level set at reference point xi of the rest shapes on sheet `g`
    /// (negative inside).
    fn level(&self, grid: &MacGrid, xi: (f64, f64), g: usize) -> f64 {
        let n = self.cylinders.len();
        let layers = self
            .layers
            .iter()
            .enumerate()
            .filter(|(l, _)| self.sheet_of[n + l] == g)
            .map(|(_, l)| l.level(xi.1, grid.ly))
            .fold(f64::INFINITY, f64::min);
        self.cylinder_level(grid, xi, g).min(layers)
    }

    /// min over the cylinders of sheet `g` of |xi - c| - R: over those in the bins around xi when
    /// that is within the bins' reach, else over all.
    fn cylinder_level(&self, grid: &MacGrid, xi: (f64, f64), g: usize) -> f64 {
        let wrap = |d: f64, l: f64| d - l * (d / l).round();
        let periodic_y = grid.y_boundary == YBoundary::Periodic;
        let level = |c: &Cylinder| {
            let ex = wrap(xi.0 - c.x, grid.lx);
            let ey = if periodic_y {
                wrap(xi.1 - c.y, grid.ly)
            } else {
                xi.1 - c.y
            };
            ex.hypot(ey) - c.radius
        };
        let on_sheet = |k: &usize| self.sheet_of[*k] == g;
        if let Some(bins) = &self.bins {
            let near = bins
                .around(xi.0, xi.1)
                .filter(on_sheet)
                .map(|k| level(&self.cylinders[k]))
                .fold(f64::INFINITY, f64::min);
            if near <= bins.reach() {
                return near;
            }
        }
        (0..self.cylinders.len())
            .filter(on_sheet)
            .map(|k| level(&self.cylinders[k]))
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether the cell centre is inside a rigid core of sheet `g` (held at rest, d = 0).
    fn in_core(&self, grid: &MacGrid, i: usize, j: usize, g: usize) -> bool {
        let x = (grid.x_centre(i), grid.y_centre(j));
        let f = self.core_radius_fraction;
        if f <= 0.0 {
            return false;
        }
        let wrap = |d: f64, l: f64| d - l * (d / l).round();
        let inside = |k: usize| {
            let c = &self.cylinders[k];
            let ey = if grid.y_boundary == YBoundary::Periodic {
                wrap(x.1 - c.y, grid.ly)
            } else {
                x.1 - c.y
            };
            self.sheet_of[k] == g && wrap(x.0 - c.x, grid.lx).hypot(ey) < f * c.radius
        };
        // A core holds points within its radius of its centre, less than a bin's width away.
        match &self.bins {
            Some(bins) => bins.around(x.0, x.1).any(inside),
            None => (0..self.cylinders.len()).any(inside),
        }
    }
}

/// The velocity at the cell centres, (u, v).
type Velocity = (Array2<f64>, Array2<f64>);

impl ReferenceMap {
    /// The maps at rest, on `Bodies::sheets` sheets.
    pub fn at_rest(grid: &MacGrid, bodies: &Bodies) -> Self {
        ReferenceMap {
            sheets: (0..bodies.sheets())
                .map(|g| Sheet::at_rest(grid, bodies, g))
                .collect(),
        }
    }

    /// The largest component of the centre velocity over the material cells of every body: the
    /// only cells whose d `advance` carries (the rest is extrapolated from them), so the speed
    /// that bounds the map's step. The fluid slipping past the surface in the band does not count.
    pub fn material_speed(&self, grid: &MacGrid, flow: &Flow) -> f64 {
        self.sheets
            .iter()
            .map(|s| s.material_speed(grid, flow))
            .fold(0.0, f64::max)
    }

    /// The solid fraction of every cell: the sum of the sheets', at most 1.
    pub fn solid_fraction(&self) -> Array2<f64> {
        let mut sum = self.sheets[0].fraction.clone();
        if self.sheets.len() > 1 {
            for sheet in &self.sheets[1..] {
                sum += &sheet.fraction;
            }
            sum.mapv_inplace(|s| s.min(1.0));
        }
        sum
    }

    /// B of every cell and node: a body's own where it alone holds solid, and where two bodies'
    /// solid meets their mean weighted by the solid fractions (so that the neo-Hookean stress
    /// s G (B - I) there is the sum of the two bodies'). Also the number of folded material cells
    /// and nodes (`Sheet::left_cauchy_green`).
    pub fn left_cauchy_green(&self, grid: &MacGrid) -> (BField, usize) {
        let (mut parts, mut folds) = (Vec::new(), 0);
        for sheet in &self.sheets {
            let (b, f) = sheet.left_cauchy_green(grid);
            parts.push(b);
            folds += f;
        }
        if parts.len() == 1 {
            return (parts.remove(0), folds);
        }
        let mut b = BField::identity_centred(grid);
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let of_sheets = self.sheets.iter().zip(&parts);
                let weighted = of_sheets.map(|(s, p)| (s.fraction[[i, j]], p.at(i, j)));
                if let Some(mean) = weighted_mean(weighted) {
                    b.set(i, j, mean);
                }
            }
        }
        let mut node = Array2::zeros((grid.nx, grid.ny + 1));
        for j in 0..grid.node_rows() {
            for i in 0..grid.nx {
                let of_sheets = self.sheets.iter().zip(&parts);
                let weighted = of_sheets.map(|(s, p)| {
                    let xy = p.node_xy.as_ref().map_or(0.0, |n| n[[i, j]]);
                    let b = Sym2 {
                        xx: 0.0,
                        xy,
                        yy: 0.0,
                    };
                    (grid.node_mean(&s.fraction, i, j), b)
                });
                node[[i, j]] = weighted_mean(weighted).map_or(0.0, |m| m.xy);
            }
        }
        grid.repeat_first_node_row(&mut node);
        b.node_xy = Some(node);
        (b, folds)
    }

    /// One step of D d / Dt = u on every sheet (`Sheet::advance`).
    pub fn advance(&mut self, grid: &MacGrid, flow: &Flow, bodies: &Bodies, dt: f64) {
        let mut vel = (grid.zeros(), grid.zeros());
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                let (uc, vc) = flow.centre_velocity(grid, i, j);
                vel.0[[i, j]] = uc;
                vel.1[[i, j]] = vc;
            }
        }
        for (g, sheet) in self.sheets.iter_mut().enumerate() {
            sheet.advance(grid, &vel, bodies, g, dt);
        }
    }

    /// The sheets' solid fractions from their maps (a map read back from a checkpoint).
    pub fn refresh(&mut self, grid: &MacGrid, bodies: &Bodies) {
        for (g, sheet) in self.sheets.iter_mut().enumerate() {
            sheet.derive_surface(grid, bodies, g);
        }
    }

    /// Each sheet with the solid fraction that weighs its displacement: its own, or on a single
    /// sheet the mixture's `solid`.
    pub fn weighted<'a>(
        &'a self,
        solid: &'a Array2<f64>,
    ) -> impl Iterator<Item = (&'a Sheet, &'a Array2<f64>)> + 'a {
        let one = self.sheets.len() == 1;
        self.sheets
            .iter()
            .map(move |s| (s, if one { solid } else { &s.fraction }))
    }
}

/// The mean of the tensors of positive weight, weighted; the tensor itself when only one has
/// weight; None when none has.
fn weighted_mean(parts: impl Iterator<Item = (f64, Sym2)>) -> Option<Sym2> {
    let (mut w, mut count, mut last) = (0.0, 0, None);
    let mut sum = Sym2 {
        xx: 0.0,
        xy: 0.0,
        yy: 0.0,
    };
    for (s, b) in parts.filter(|(s, _)| *s > 0.0) {
        w += s;
        sum.xx += s * b.xx;
        sum.xy += s * b.xy;
        sum.yy += s * b.yy;
        count += 1;
        last = Some(b);
    }
    match count {
        0 => None,
        1 => last,
        _ => Some(Sym2 {
            xx: sum.xx / w,
            xy: sum.xy / w,
            yy: sum.yy / w,
        }),
    }
}

impl Sheet {
    /// Sheet `g` at rest: d = 0 in the solid and its extrapolation layers.
    fn at_rest(grid: &MacGrid, bodies: &Bodies, g: usize) -> Self {
        let mut m = Sheet {
            dx: grid.zeros(),
            dy: grid.zeros(),
            solid: Array2::from_elem((grid.nx, grid.ny), false),
            fraction: grid.zeros(),
            distance: grid.filled(f64::NAN),
        };
        m.solid = m.level_set(grid, bodies, g).mapv(|p| p <= 0.0);
        m.keep_near_solid(grid);
        m.derive_surface(grid, bodies, g);
        m
    }

    /// The largest component of the centre velocity over the material cells: the only cells
    /// whose d `advance` carries (the rest is extrapolated from them), so the speed that bounds
    /// the map's step. The fluid slipping past the surface in the band does not count.
    fn material_speed(&self, grid: &MacGrid, flow: &Flow) -> f64 {
        let material = self.solid.indexed_iter().filter(|(_, &m)| m);
        flow.fastest_centre(grid, material.map(|(c, _)| c))
    }

    fn defined(&self, i: usize, j: usize) -> bool {
        self.dx[[i, j]].is_finite()
    }

    /// psi of sheet `g` at cell centres (NaN where d is undefined).
    fn level_set(&self, grid: &MacGrid, bodies: &Bodies, g: usize) -> Array2<f64> {
        let mut psi = grid.filled(f64::NAN);
        for ((i, j), p) in psi.indexed_iter_mut() {
            if self.defined(i, j) {
                let xi = (
                    grid.x_centre(i) - self.dx[[i, j]],
                    grid.y_centre(j) - self.dy[[i, j]],
                );
                *p = bodies.level(grid, xi, g);
            }
        }
        psi
    }

    /// Central (one-sided next to undefined cells) difference of `a` at (i, j). At a wall,
    /// `at_wall` says what lies beyond: `Wall::Zero`, a field that vanishes on the wall (the
    /// displacement: material on a no-slip wall never moves, so a solid touching it is bonded to
    /// it), taken as the mirror image -a; `Wall::Open`, nothing (one-sided). With `material`,
    /// where one neighbour along a line is material and the other is not, the difference is
    /// one-sided toward the material one.
    fn gradient(
        grid: &MacGrid,
        a: &Array2<f64>,
        (i, j): (usize, usize),
        at_wall: Wall,
        material: Option<&Array2<bool>>,
    ) -> (f64, f64) {
        let c = a[[i, j]];
        let is_material = |n: (usize, usize)| material.is_none_or(|m| m[n]);
        let value = |n: (usize, usize)| a[n].is_finite().then_some((a[n], is_material(n)));
        let beyond = |next: Option<usize>| match (next, at_wall) {
            (Some(n), _) => value((i, n)),
            // The mirror of a material cell is material.
            (None, Wall::Zero) => Some((-c, is_material((i, j)))),
            (None, Wall::Open) => None,
        };
        let pair = |plus: Option<(f64, bool)>, minus: Option<(f64, bool)>, h: f64| {
            // Toward the material side where only one side is material.
            let (plus, minus) = match (plus, minus) {
                (Some((_, false)), Some((_, true))) => (None, minus),
                (Some((_, true)), Some((_, false))) => (plus, None),
                other => other,
            };
            match (plus, minus) {
                (Some((p, _)), Some((m, _))) => (p - m) / (2.0 * h),
                (Some((p, _)), None) => (p - c) / h,
                (None, Some((m, _))) => (c - m) / h,
                (None, None) => 0.0,
            }
        };
        let gx = pair(value((grid.east(i), j)), value((grid.west(i), j)), grid.dx);
        let gy = pair(beyond(grid.north(j)), beyond(grid.south(j)), grid.dy);
        (gx, gy)
    }

    /// The solid fraction of sheet `g`'s bodies in every cell, and with several sheets the
    /// distance from their surfaces, psi / |grad psi|, over the whole band.
    fn derive_surface(&mut self, grid: &MacGrid, bodies: &Bodies, g: usize) {
        let psi = self.level_set(grid, bodies, g);
        let mut s = grid.zeros();
        let mut distance = (bodies.sheets() > 1).then(|| grid.filled(f64::NAN));
        for ((i, j), out) in s.indexed_iter_mut() {
            let p = psi[[i, j]];
            let near = self.solid[[i, j]] || neighbours(grid, i, j).any(|a| self.solid[a]);
            if !p.is_finite() || !(near || distance.is_some()) {
                continue;
            }
            let (gx, gy) = Self::gradient(grid, &psi, (i, j), Wall::Open, None);
            let norm = gx.hypot(gy).max(1e-3);
            if let Some(d) = distance.as_mut() {
                d[[i, j]] = p / norm;
            }
            if near {
                let w = (gx.abs() * grid.dx + gy.abs() * grid.dy) / norm;
                *out = (0.5 - p / (norm * w)).clamp(0.0, 1.0);
            }
        }
        self.fraction = s;
        if let Some(d) = distance {
            self.distance = d;
        }
    }

    /// B = F F^T from F^-1 = I - grad d, scaled to det B = 1, where the sheet's solid fraction is
    /// positive; I elsewhere. Where grad xi is singular or inverted (a cell outside the bodies,
    /// d extrapolated across a fold, or a folded material cell), the mean B of the cell's
    /// material neighbours. Also the number of material cells and nodes found folded.
    fn left_cauchy_green(&self, grid: &MacGrid) -> (BField, usize) {
        let solid = &self.fraction;
        let mut b = BField::identity_centred(grid);
        let mut inverted = Vec::new();
        for ((i, j), &s) in solid.indexed_iter() {
            if s <= 0.0 || !self.defined(i, j) {
                continue;
            }
            let m = Some(&self.solid);
            let (dxx, dxy) = Self::gradient(grid, &self.dx, (i, j), Wall::Zero, m);
            let (dyx, dyy) = Self::gradient(grid, &self.dy, (i, j), Wall::Zero, m);
            // grad xi = [[1 - d(dx)/dx, -d(dx)/dy], [-d(dy)/dx, 1 - d(dy)/dy]]
            let (a, bb, c, d) = (1.0 - dxx, -dxy, -dyx, 1.0 - dyy);
            let det = a * d - bb * c;
            if det.is_finite() && det > 0.0 {
                b.set(i, j, strain(a, bb, c, d));
            } else {
                inverted.push((i, j));
            }
        }
        let mut folds = inverted.iter().filter(|&&c| self.solid[c]).count();
        // There the mean B of the neighbours inside a body (I without any).
        for (i, j) in inverted {
            let inside: Vec<Sym2> = neighbours(grid, i, j)
                .filter(|&a| self.solid[a])
                .map(|(a, c)| b.at(a, c))
                .collect();
            if !inside.is_empty() {
                let n = inside.len() as f64;
                let sum = inside.iter().fold(
                    Sym2 {
                        xx: 0.0,
                        xy: 0.0,
                        yy: 0.0,
                    },
                    |s, t| Sym2 {
                        xx: s.xx + t.xx,
                        xy: s.xy + t.xy,
                        yy: s.yy + t.yy,
                    },
                );
                let mean = Sym2 {
                    xx: sum.xx / n,
                    xy: sum.xy / n,
                    yy: sum.yy / n,
                };
                b.set(i, j, mean.isochoric());
            }
        }
        let (node_xy, folded_nodes) = self.node_shear(grid, solid, &b);
        b.node_xy = Some(node_xy);
        folds += folded_nodes;
        (b, folds)
    }

    /// B_xy at every node from the gradient of d across the node's four cells, the compact
    /// stencil of the shear stress's divergence onto the faces (the centres' central differences
    /// skip every other cell: a displacement alternating from cell to cell would carry no shear
    /// stress, and the solid could creep in that mode). On a wall d = 0 (`Wall::Zero`): the
    /// cells beyond it mirror the ones inside. Where a node's cells are not all defined, or
    /// their gradient inverts, the mean of the centres' B_xy; 0 where the node has no solid.
    /// Also the number of nodes among four material cells whose gradient inverted (folds).
    fn node_shear(&self, grid: &MacGrid, solid: &Array2<f64>, b: &BField) -> (Array2<f64>, usize) {
        let mut out = Array2::zeros((grid.nx, grid.ny + 1));
        let mut folds = 0;
        for j in 0..grid.node_rows() {
            for i in 0..grid.nx {
                if grid.node_mean(solid, i, j) <= 0.0 {
                    continue;
                }
                // The node's cells that are material (centre inside a body): with some, the
                // compact gradient mixes in d extrapolated into the fluid.
                let material = grid.node_cells(i, j).filter(|&c| self.solid[c]).count();
                let all = material == grid.node_cells(i, j).count();
                let compact = match (material > 0)
                    .then(|| self.node_gradient(grid, i, j))
                    .flatten()
                {
                    Some([gxx, gxy, gyx, gyy]) => {
                        let (a, bb, c, d) = (1.0 - gxx, -gxy, -gyx, 1.0 - gyy);
                        let det = a * d - bb * c;
                        let valid = det.is_finite() && det > 0.0;
                        folds += usize::from(all && !valid);
                        valid.then(|| strain(a, bb, c, d).xy)
                    }
                    None => None,
                };
                out[[i, j]] = compact.unwrap_or_else(|| grid.node_mean(&b.xy, i, j));
            }
        }
        grid.repeat_first_node_row(&mut out);
        (out, folds)
    }

    /// grad d at node (i, j) as [d(dx)/dx, d(dx)/dy, d(dy)/dx, d(dy)/dy], from the four cells
    /// around it (mirrored across a wall); None if one of them is undefined.
    fn node_gradient(&self, grid: &MacGrid, i: usize, j: usize) -> Option<[f64; 4]> {
        let w = grid.west(i);
        let row = |jj: Option<usize>, a: &Array2<f64>| -> Option<(f64, f64)> {
            jj.map(|jj| (a[[w, jj]], a[[i, jj]]))
        };
        let (above, below) = grid.rows_around_node(j);
        let mut g = [0.0; 4];
        for (k, a) in [&self.dx, &self.dy].into_iter().enumerate() {
            // (west, east) of the rows above and below, a wall's row the mirror of the other.
            let (n, s) = match (row(above, a), row(below, a)) {
                (Some(n), Some(s)) => (n, s),
                (Some(n), None) => (n, (-n.0, -n.1)),
                (None, Some(s)) => ((-s.0, -s.1), s),
                (None, None) => return None,
            };
            let gx = ((n.1 + s.1) - (n.0 + s.0)) / (2.0 * grid.dx);
            let gy = ((n.0 + n.1) - (s.0 + s.1)) / (2.0 * grid.dy);
            if !(gx.is_finite() && gy.is_finite()) {
                return None;
            }
            g[2 * k] = gx;
            g[2 * k + 1] = gy;
        }
        Some(g)
    }

    /// One step of D d / Dt = u (`vel` at the cell centres) by Heun's method with second-order
    /// upwind (minmod-limited) differences, then d = 0 in the rigid cores of sheet `g`,
    /// re-extrapolation outside the solid and the new solid fraction.
    fn advance(&mut self, grid: &MacGrid, vel: &Velocity, bodies: &Bodies, g: usize, dt: f64) {
        let start = self.clone();
        let k1 = self.rate(grid, vel);
        self.add(&k1, dt);
        let k2 = self.rate(grid, vel);
        *self = start;
        self.add(&k1, 0.5 * dt);
        self.add(&k2, 0.5 * dt);
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                if bodies.in_core(grid, i, j, g) {
                    self.dx[[i, j]] = 0.0;
                    self.dy[[i, j]] = 0.0;
                }
            }
        }
        let psi = self.level_set(grid, bodies, g);
        let before = self.solid.clone();
        // A cell whose centre sits on the surface would join and leave the material from step to
        // step as the surface trembles, switching its neighbours' one-sided differences each
        // time: it joins only once its centre is MASK_HYSTERESIS of a cell inside, and leaves
        // only once as far outside.
        let margin = MASK_HYSTERESIS * grid.dx.min(grid.dy);
        for ((i, j), s) in self.solid.indexed_iter_mut() {
            let p = psi[[i, j]];
            *s = if before[[i, j]] {
                p <= margin
            } else {
                p <= -margin && neighbours(grid, i, j).any(|a| before[a])
            };
        }
        self.keep_near_solid(grid);
        self.derive_surface(grid, bodies, g);
    }

    fn add(&mut self, k: &(Array2<f64>, Array2<f64>), dt: f64) {
        self.dx.zip_mut_with(&k.0, |d, r| *d += dt * r);
        self.dy.zip_mut_with(&k.1, |d, r| *d += dt * r);
    }

    /// u - (u . grad) d at every defined cell (NaN stays NaN).
    fn rate(&self, grid: &MacGrid, vel: &Velocity) -> (Array2<f64>, Array2<f64>) {
        let mut r = (grid.zeros(), grid.zeros());
        for j in 0..grid.ny {
            for i in 0..grid.nx {
                if !self.defined(i, j) {
                    r.0[[i, j]] = f64::NAN;
                    r.1[[i, j]] = f64::NAN;
                    continue;
                }
                let (uc, vc) = (vel.0[[i, j]], vel.1[[i, j]]);
                for (comp, a) in [(0, &self.dx), (1, &self.dy)] {
                    let gx = upwind(along_x(grid, a, i, j), grid.dx, uc);
                    let gy = upwind(along_y(grid, a, i, j), grid.dy, vc);
                    let v = [uc, vc][comp] - uc * gx - vc * gy;
                    if comp == 0 {
                        r.0[[i, j]] = v;
                    } else {
                        r.1[[i, j]] = v;
                    }
                }
            }
        }
        r
    }

    /// Keeps d in the solid cells and in LAYERS layers of cells around them, extrapolated linearly
    /// from the cells already kept; NaN beyond.
    fn keep_near_solid(&mut self, grid: &MacGrid) {
        let mut known = self.solid.clone();
        for ((i, j), &k) in known.indexed_iter() {
            if !k {
                self.dx[[i, j]] = f64::NAN;
                self.dy[[i, j]] = f64::NAN;
            }
        }
        let neighbour = |i: usize, j: usize, di: i64, dj: i64| -> Option<(usize, usize)> {
            let ii = (i as i64 + di).rem_euclid(grid.nx as i64) as usize;
            let mut jj = j;
            for _ in 0..dj.unsigned_abs() {
                jj = if dj > 0 {
                    grid.north(jj)?
                } else {
                    grid.south(jj)?
                };
            }
            Some((ii, jj))
        };
        for _ in 0..LAYERS {
            let mut next = Vec::new();
            for j in 0..grid.ny {
                for i in 0..grid.nx {
                    if known[[i, j]] {
                        continue;
                    }
                    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
                    let (mut cx, mut cy, mut nc) = (0.0, 0.0, 0usize);
                    for (di, dj) in [
                        (1, 0),
                        (-1, 0),
                        (0, 1),
                        (0, -1),
                        (1, 1),
                        (1, -1),
                        (-1, 1),
                        (-1, -1),
                    ] {
                        let Some(a) = neighbour(i, j, di, dj) else {
                            continue;
                        };
                        if !known[a] {
                            continue;
                        }
                        cx += self.dx[a];
                        cy += self.dy[a];
                        nc += 1;
                        if let Some(b) = neighbour(i, j, 2 * di, 2 * dj).filter(|&b| known[b]) {
                            sx += 2.0 * self.dx[a] - self.dx[b];
                            sy += 2.0 * self.dy[a] - self.dy[b];
                            n += 1;
                        }
                    }
                    if n > 0 {
                        next.push(((i, j), sx / n as f64, sy / n as f64));
                    } else if nc > 0 {
                        next.push(((i, j), cx / nc as f64, cy / nc as f64));
                    }
                }
            }
            if next.is_empty() {
                break;
            }
            for ((i, j), x, y) in next {
                self.dx[[i, j]] = x;
                self.dy[[i, j]] = y;
                known[[i, j]] = true;
            }
        }
    }
}

/// B = F F^T for grad xi = [[a, b], [c, d]] (det > 0), F = (grad xi)^-1, scaled to det B = 1.
fn strain(a: f64, b: f64, c: f64, d: f64) -> Sym2 {
    let det = a * d - b * c;
    let f = [[d / det, -b / det], [-c / det, a / det]];
    Sym2::IDENTITY.push_forward(f).isochoric()
}

/// What a field is beyond a wall, for its gradient in the cells next to it.
#[derive(Clone, Copy)]
enum Wall {
    Zero,
    Open,
}

/// The eight neighbours of a cell (fewer at walls).
fn neighbours(grid: &MacGrid, i: usize, j: usize) -> impl Iterator<Item = (usize, usize)> + '_ {
    let (e, w) = (grid.east(i), grid.west(i));
    let rows = [grid.south(j), Some(j), grid.north(j)];
    rows.into_iter()
        .flatten()
        .flat_map(move |jj| [(w, jj), (i, jj), (e, jj)])
        .filter(move |&a| a != (i, j))
}

fn minmod(a: f64, b: f64) -> f64 {
    if a * b <= 0.0 {
        0.0
    } else if a.abs() < b.abs() {
        a
    } else {
        b
    }
}

/// Second-order upwind derivative along one grid line for velocity `vel`, from the values at
/// -2h, -h, 0, +h, +2h (NaN where undefined): the upwind one-sided difference with a
/// minmod-limited curvature correction; first order where a neighbour is undefined. Flowing the
/// other way is the mirror image.
fn upwind(v: [f64; 5], h: f64, vel: f64) -> f64 {
    if vel >= 0.0 {
        upwind_positive(v[2], v[1], v[0], v[3], h)
    } else {
        -upwind_positive(v[2], v[3], v[4], v[1], h)
    }
}

/// The derivative for flow towards +h: `back1`, `back2` upwind, `ahead` downwind of `c`.
fn upwind_positive(c: f64, back1: f64, back2: f64, ahead: f64, h: f64) -> f64 {
    if !back1.is_finite() {
        return if ahead.is_finite() {
            (ahead - c) / h
        } else {
            0.0
        };
    }
    let back = c - back1;
    let fwd = if ahead.is_finite() { ahead - c } else { back };
    let upwind_curvature = if back2.is_finite() {
        back - (back1 - back2)
    } else {
        fwd - back
    };
    (back + 0.5 * minmod(fwd - back, upwind_curvature)) / h
}

/// The five values along x through (i, j) (periodic).
fn along_x(grid: &MacGrid, a: &Array2<f64>, i: usize, j: usize) -> [f64; 5] {
    let (e, w) = (grid.east(i), grid.west(i));
    [
        a[[grid.west(w), j]],
        a[[w, j]],
        a[[i, j]],
        a[[e, j]],
        a[[grid.east(e), j]],
    ]
}

/// The five values along y through (i, j), NaN beyond a wall.
fn along_y(grid: &MacGrid, a: &Array2<f64>, i: usize, j: usize) -> [f64; 5] {
    let get = |jj: Option<usize>| jj.map_or(f64::NAN, |jj| a[[i, jj]]);
    let (n, s) = (grid.north(j), grid.south(j));
    [
        get(s.and_then(|k| grid.south(k))),
        get(s),
        a[[i, j]],
        get(n),
        get(n.and_then(|k| grid.north(k))),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_binned_level_set_and_cores_are_those_of_all_cylinders() {
        // A 7 x 6 lattice with one site empty and radii that vary, walls and periodic along y,
        // points inside, beside and far from the cylinders and beyond the domain.
        for y_boundary in [YBoundary::Walls, YBoundary::Periodic] {
            let grid = MacGrid::new(70, 60, 3.5, 3.0, y_boundary);
            let cylinders: Vec<Cylinder> = (0..42)
                .filter(|&k| k != 17)
                .map(|k| Cylinder {
                    x: 0.25 + 0.5 * (k % 7) as f64 + 0.1 * ((k / 7) % 2) as f64,
                    y: 0.25 + 0.5 * (k / 7) as f64,
                    radius: 0.15 + 0.01 * (k % 5) as f64,
                })
                .collect();
            for sharing in [MapSharing::Shared, MapSharing::PerBody] {
                binned_level_set_and_cores_are_all_cylinders(&grid, &cylinders, sharing);
            }
        }
    }

    /// The binned level set and cores of every sheet against those taken over all cylinders.
    fn binned_level_set_and_cores_are_all_cylinders(
        grid: &MacGrid,
        cylinders: &[Cylinder],
        sharing: MapSharing,
    ) {
        let bodies = Bodies::new(grid, cylinders, &[], 0.4, sharing);
        assert!(bodies.bins.is_some());
        let all = Bodies {
            bins: None,
            ..Bodies::new(grid, cylinders, &[], 0.4, sharing)
        };
        let mut fast = 0;
        for n in 0..4000 {
            // A quasi-random point over [-0.5, 4) x [-0.5, 3.5).
            let (a, b) = (
                (n as f64 * 0.618_034).fract(),
                (n as f64 * 0.754_878).fract(),
            );
            let xi = (-0.5 + 4.5 * a, -0.5 + 4.0 * b);
            for g in 0..bodies.sheets() {
                let level = bodies.cylinder_level(grid, xi, g);
                assert_eq!(level, all.cylinder_level(grid, xi, g), "at {xi:?}");
                fast += usize::from(level <= bodies.bins.as_ref().unwrap().reach());
            }
        }
        // On one sheet (of all cylinders) the bins answer most points.
        if sharing == MapSharing::Shared {
            assert!(fast > 3000, "the bins answer most points: {fast}");
        }
        for g in 0..bodies.sheets() {
            for j in 0..grid.ny {
                for i in 0..grid.nx {
                    assert_eq!(bodies.in_core(grid, i, j, g), all.in_core(grid, i, j, g));
                }
            }
        }
    }

    #[test]
    fn bodies_within_reach_of_each_other_take_different_sheets() {
        // A hexagonal lattice of spacing 1.15 D (gap 0.15 D) at 34 cells per D: neighbours
        // never share a sheet, and the lattice takes few.
        let grid = MacGrid::new(272, 306, 8.0, 9.0, YBoundary::Walls);
        let (d, a) = (1.0, 1.15);
        let mut cylinders = Vec::new();
        for row in 0..7 {
            for col in 0..7 {
                let shift = if row % 2 == 1 { 0.5 * a } else { 0.0 };
                cylinders.push(Cylinder {
                    x: 0.5 + col as f64 * a + shift,
                    y: 1.0 + row as f64 * a * 3f64.sqrt() / 2.0,
                    radius: 0.5 * d,
                });
            }
        }
        let layers = [Layer {
            wall: crate::geometry::Wall::Bottom,
            thickness: 0.2,
        }];
        let bodies = Bodies::new(&grid, &cylinders, &layers, 0.0, MapSharing::PerBody);
        let reach = sheet_reach(&grid, &cylinders);
        for (k, a) in cylinders.iter().enumerate() {
            for (m, b) in cylinders.iter().enumerate().skip(k + 1) {
                let gap = (a.x - b.x).hypot(a.y - b.y) - a.radius - b.radius;
                if gap < reach {
                    assert_ne!(bodies.sheet_of[k], bodies.sheet_of[m], "{k} and {m}");
                }
            }
        }
        // The first row sits 0.3 D above the layer.
        let n = cylinders.len();
        assert!((0..7).all(|k| bodies.sheet_of[k] != bodies.sheet_of[n]));
        assert!((3..=5).contains(&bodies.sheets()), "{}", bodies.sheets());
        let shared = Bodies::new(&grid, &cylinders, &layers, 0.0, MapSharing::Shared);
        assert_eq!(shared.sheets(), 1);
    }

    #[test]
    fn a_fold_in_the_material_takes_its_neighbours_strain_and_is_counted() {
        // A cylinder at rest with one interior cell's d pulled three cells along x: the central
        // difference of the cell west of it spans the pull, grad xi there inverts.
        let grid = MacGrid::new(40, 40, 1.0, 1.0, YBoundary::Walls);
        let cylinders = [Cylinder {
            x: 0.5,
            y: 0.5,
            radius: 0.3,
        }];
        let bodies = Bodies::new(&grid, &cylinders, &[], 0.0, MapSharing::PerBody);
        let mut map = ReferenceMap::at_rest(&grid, &bodies);
        map.sheets[0].dx[[20, 20]] = 3.0 * grid.dx;
        let (b, folds) = map.left_cauchy_green(&grid);
        // The cell (19, 20) and the two nodes west of the pulled cell whose compact gradient
        // spans it.
        assert!(folds >= 1, "{folds}");
        for ((i, j), &s) in map.sheets[0].fraction.indexed_iter() {
            if s > 0.0 {
                let (lo, _) = b.at(i, j).eigenvalues();
                assert!(lo > 0.0, "B not positive definite at ({i}, {j})");
            }
        }
        // The folded cell's B is its material neighbours' mean, B of a cell at rest far away I.
        assert!((b.at(19, 20).det() - 1.0).abs() < 1e-12);
        assert_eq!(b.at(10, 20), Sym2::IDENTITY);
    }

    #[test]
    fn two_bodies_on_their_own_sheets_add_their_solid_and_weigh_their_strain() {
        // Two cylinders a quarter of a cell into each other: two sheets, each at rest holding
        // its own body; the solid fractions add, and B where both hold solid is their weighted
        // mean.
        let grid = MacGrid::new(64, 32, 2.0, 1.0, YBoundary::Walls);
        let cylinders = [
            Cylinder {
                x: 0.6,
                y: 0.5,
                radius: 0.3,
            },
            Cylinder {
                x: 1.1921875,
                y: 0.5,
                radius: 0.3,
            },
        ];
        let bodies = Bodies::new(&grid, &cylinders, &[], 0.0, MapSharing::PerBody);
        assert_eq!(bodies.sheets(), 2);
        let mut map = ReferenceMap::at_rest(&grid, &bodies);
        let solid = map.solid_fraction();
        let area: f64 = solid.sum() * grid.dx * grid.dy;
        let exact = 2.0 * std::f64::consts::PI * 0.09;
        assert!((area - exact).abs() < 0.01 * exact, "{area} vs {exact}");
        // Each sheet holds one body: its material cells lie on its own side.
        for (g, sheet) in map.sheets.iter().enumerate() {
            for ((i, _), &m) in sheet.solid.indexed_iter() {
                if m {
                    let x = grid.x_centre(i);
                    assert!((x - cylinders[g].x).abs() < 0.31, "sheet {g} at x = {x}");
                }
            }
        }
        // A uniform shear of the second body's map alone: where only the first holds solid B
        // is I, where only the second B is the shear's, between the weighted mean.
        let second = &mut map.sheets[1];
        for ((_, j), d) in second.dx.indexed_iter_mut() {
            if d.is_finite() {
                *d = 0.1 * grid.y_centre(j);
            }
        }
        let (b, _) = map.left_cauchy_green(&grid);
        let j = 16;
        let only = |g: usize, i: usize| {
            map.sheets[g].fraction[[i, j]] > 0.0 && map.sheets[1 - g].fraction[[i, j]] == 0.0
        };
        let i0 = (0..grid.nx).find(|&i| only(0, i)).unwrap();
        let i1 = (0..grid.nx).find(|&i| only(1, i)).unwrap();
        approx::assert_abs_diff_eq!(b.at(i0, j).xy, 0.0, epsilon = 1e-12);
        approx::assert_abs_diff_eq!(b.at(i1, j).xy, 0.1, epsilon = 1e-12);
        let fraction = |g: usize, i: usize| map.sheets[g].fraction[[i, j]];
        let both = (0..grid.nx)
            .find(|&i| fraction(0, i) > 0.0 && fraction(1, i) > 0.0)
            .expect("a cell where the two bodies' solid meets");
        let (s0, s1) = (fraction(0, both), fraction(1, both));
        approx::assert_abs_diff_eq!(b.at(both, j).xy, 0.1 * s1 / (s0 + s1), epsilon = 1e-12);
        approx::assert_abs_diff_eq!(solid[[both, j]], (s0 + s1).min(1.0), epsilon = 1e-15);
    }
}
