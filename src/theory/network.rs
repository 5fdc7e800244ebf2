//! Honeycomb resistor networks between two parallel bus bars, solved through PETSc KSP.
//!
//! The honeycomb is built as a brick wall: nodes (i, j) on a rectangular index grid, a bond to
//! (i + 1, j) always and to (i, j + 1) when i + j is even, so every interior node has three bonds
//! (z = 3). A network of `cells_along` x `cells_across` hexagons has 2 cells_along + 1 nodes per
//! brick row and cells_across + 1 rows. Conventions, each an option:
//! - orientation `zigzag`: the bus bars are the first and last node columns (i = 0 and i = max), so
//!   the current runs along the brick rows; `armchair`: the bars are the first and last rows.
//! - sides `free` (no bonds beyond the network) or `periodic` (the two sides parallel to the current
//!   are joined, which needs an even count where parity matters).
//!   The bars touch every node of their column (row) and nothing else; the voltage is 1 across them.
//!
//! gamma is the effective conductance of the network in units of one bond's conductance.

use crate::petsc::{Gather, Ksp, Matrix, Partition, Result, Session, SparseRows, Vector};
use serde::Serialize;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Orientation {
    Zigzag,
    Armchair,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Sides {
    Free,
    Periodic,
}

#[derive(Debug, Clone, Copy, Serialize)]
pub struct Network {
    pub cells_along: usize,
    pub cells_across: usize,
    pub orientation: Orientation,
    pub sides: Sides,
}

/// A bond between two nodes, with its conductance (f64::INFINITY for a shorted bond).
#[derive(Debug, Clone, Copy)]
pub struct Bond {
    pub a: usize,
    pub b: usize,
    pub g: f64,
}

/// Nodes, bonds, and which nodes sit on each bus bar.
pub struct Graph {
    pub nodes: usize,
    pub bonds: Vec<Bond>,
    pub high: Vec<usize>,
    pub low: Vec<usize>,
}

impl Network {
    /// The graph with every bond of conductance 1.
    pub fn graph(&self) -> Graph {
        let nx = 2 * self.cells_along + 1;
        let ny = self.cells_across + 1;
        let periodic = self.sides == Sides::Periodic;
        let id = |i: usize, j: usize| j * nx + i;
        let mut bonds = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                if i + 1 < nx {
                    bonds.push(Bond {
                        a: id(i, j),
                        b: id(i + 1, j),
                        g: 1.0,
                    });
                }
                if (i + j).is_multiple_of(2) && j + 1 < ny {
                    bonds.push(Bond {
                        a: id(i, j),
                        b: id(i, j + 1),
                        g: 1.0,
                    });
                }
            }
        }
        let (mut high, mut low): (Vec<usize>, Vec<usize>) = match self.orientation {
            Orientation::Zigzag => (
                (0..ny).map(|j| id(0, j)).collect(),
                (0..ny).map(|j| id(nx - 1, j)).collect(),
            ),
            Orientation::Armchair => (
                (0..nx).map(|i| id(i, 0)).collect(),
                (0..nx).map(|i| id(i, ny - 1)).collect(),
            ),
        };
        if periodic {
            match self.orientation {
                // Join the top row to the bottom row with the vertical bonds the brick pattern would
                // place there; the bars stay the end columns.
                Orientation::Zigzag => {
                    for i in 0..nx {
                        if (i + ny - 1).is_multiple_of(2) {
                            bonds.push(Bond {
                                a: id(i, ny - 1),
                                b: id(i, 0),
                                g: 1.0,
                            });
                        }
                    }
                }
                // Join the last column to the first with horizontal bonds.
                Orientation::Armchair => {
                    for j in 0..ny {
                        bonds.push(Bond {
                            a: id(nx - 1, j),
                            b: id(0, j),
                            g: 1.0,
                        });
                    }
                }
            }
        }
        high.sort_unstable();
        low.sort_unstable();
        Graph {
            nodes: nx * ny,
            bonds,
            high,
            low,
        }
    }
}

/// Effective conductance between the bars for the bonds' conductances, by a sparse solve of
/// Kirchhoff's equations (CG + Jacobi, relative tolerance 1e-12). Shorted bonds merge their nodes.
pub fn conductance(session: &Session, graph: &Graph) -> Result<f64> {
    // Merge the nodes joined by shorted bonds (union-find), then number the free nodes.
    let mut parent: Vec<usize> = (0..graph.nodes).collect();
    fn root(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    for b in graph.bonds.iter().filter(|b| b.g.is_infinite()) {
        let (ra, rb) = (root(&mut parent, b.a), root(&mut parent, b.b));
        parent[ra] = rb;
    }
    // Potential fixed at 1 on the high bar, 0 on the low bar (a bar is one node after merging).
    let mut fixed: Vec<Option<f64>> = vec![None; graph.nodes];
    for &n in &graph.high {
        let r = root(&mut parent, n);
        fixed[r] = Some(1.0);
    }
    for &n in &graph.low {
        let r = root(&mut parent, n);
        if fixed[r] == Some(1.0) {
            return Ok(f64::INFINITY); // a shorted path joins the bars
        }
        fixed[r] = Some(0.0);
    }
    let roots: Vec<usize> = (0..graph.nodes).map(|n| root(&mut parent, n)).collect();
    let mut index = vec![usize::MAX; graph.nodes];
    let mut free = 0;
    for n in 0..graph.nodes {
        if roots[n] == n && fixed[n].is_none() {
            index[n] = free;
            free += 1;
        }
    }
    let mut entries: Vec<Vec<(usize, f64)>> = vec![Vec::new(); free];
    let mut rhs = vec![0.0; free];
    for b in graph.bonds.iter().filter(|b| b.g.is_finite()) {
        let (a, c) = (roots[b.a], roots[b.b]);
        if a == c {
            continue;
        }
        for (x, y) in [(a, c), (c, a)] {
            if index[x] == usize::MAX {
                continue;
            }
            entries[index[x]].push((index[x], b.g));
            match fixed[y] {
                Some(v) => rhs[index[x]] += b.g * v,
                None => entries[index[x]].push((index[y], -b.g)),
            }
        }
    }
    let mut potential = vec![0.0; graph.nodes];
    if free > 0 {
        let mut rows = SparseRows::with_capacity(free, 4 * free);
        for e in entries.iter_mut() {
            rows.push_row(e);
        }
        // Every rank holds the whole network and solves its share of the rows.
        let part = Partition::new(session, free, 1)?;
        let a = Matrix::from_rows(session, &rows.slice(part.rows.clone()), part.rows.start)?;
        let ksp = Ksp::new(session, "network_")?;
        ksp.set_operators(&a, &a)?;
        session.options().insert_string("-network_ksp_type cg -network_pc_type jacobi -network_ksp_rtol 1e-12 -network_ksp_max_it 100000")?;
        ksp.set_from_options()?;
        let b = Vector::from_slice(session, part.local(&rhs))?;
        let mut x = Vector::new(session, part.len())?;
        ksp.solve(&b, &mut x)?;
        let x = Gather::new(session, &x)?.all(&x)?;
        for n in 0..graph.nodes {
            let r = roots[n];
            potential[n] = fixed[r].unwrap_or_else(|| x[index[r]]);
        }
    } else {
        for n in 0..graph.nodes {
            potential[n] = fixed[roots[n]].unwrap_or(0.0);
        }
    }
    // Current out of the high bar: through every finite bond from a node at the bar's potential to
    // one that is not on the bar.
    let on_high = |n: usize| fixed[roots[n]] == Some(1.0);
    let mut current = 0.0;
    for b in graph.bonds.iter().filter(|b| b.g.is_finite()) {
        match (on_high(b.a), on_high(b.b)) {
            (true, false) => current += b.g * (1.0 - potential[b.b]),
            (false, true) => current += b.g * (1.0 - potential[b.a]),
            _ => {}
        }
    }
    Ok(current)
}

/// Effective-medium conductance (Kirkpatrick) of bonds that are g with probability p and shorted
/// otherwise, coordination z: <(g_m - g_b) / (g_b + (z/2 - 1) g_m)> = 0 gives
/// g_m = g (z/2 - 1 + ... ) in closed form g_m = g / (p - (1 - p)(z/2 - 1)); infinite once the
/// shorted fraction 1 - p reaches 2/z.
pub fn effective_medium(g: f64, p: f64, z: f64) -> f64 {
    let d = p - (1.0 - p) * (0.5 * z - 1.0);
    if d <= 0.0 {
        f64::INFINITY
    } else {
        g / d
    }
}

/// Mean and standard error of the effective conductance over `realisations` random networks whose
/// bonds are 1 with probability p and shorted otherwise (a seeded generator).
pub fn random_conductance(
    session: &Session,
    net: &Network,
    p: f64,
    realisations: usize,
    seed: u64,
) -> Result<(f64, f64)> {
    let mut rng = crate::geometry::rng::SplitMix64::new(seed);
    let mut values = Vec::with_capacity(realisations);
    for _ in 0..realisations {
        let mut g = net.graph();
        for b in g.bonds.iter_mut() {
            if rng.uniform() >= p {
                b.g = f64::INFINITY;
            }
        }
        values.push(conductance(session, &g)?);
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    Ok((mean, (var / n).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn effective_medium_exact_limits() {
        assert_eq!(effective_medium(2.0, 1.0, 3.0), 2.0);
        assert!(effective_medium(1.0, 1.0 / 3.0 + 1e-12, 3.0) > 1e10);
        assert!(effective_medium(1.0, 0.3, 3.0).is_infinite());
        // The paper's form K_L = alpha / ((alpha + 1) P - 1) K with alpha = 2 for z = 3.
        for p in [0.5, 0.8, 0.95] {
            assert!((effective_medium(1.0, p, 3.0) - 2.0 / (3.0 * p - 1.0)).abs() < 1e-14);
        }
    }

    fn gamma(along: usize, across: usize, orientation: Orientation, sides: Sides) -> f64 {
        let s = Session::get().unwrap();
        conductance(
            &s,
            &Network {
                cells_along: along,
                cells_across: across,
                orientation,
                sides,
            }
            .graph(),
        )
        .unwrap()
    }

    #[test]
    fn single_hexagon_by_hand() {
        // Bars on opposite vertical edges: two paths of two unit bonds in parallel.
        assert!((gamma(1, 1, Orientation::Zigzag, Sides::Free) - 1.0).abs() < 1e-10);
        // Bars on the two brick rows: the two rungs in parallel.
        assert!((gamma(1, 1, Orientation::Armchair, Sides::Free) - 2.0).abs() < 1e-10);
    }

    #[test]
    fn series_and_parallel_limits() {
        // One brick row pair along the current: two chains of 2m bonds (the rungs carry nothing).
        for m in [2, 5, 8] {
            assert!(
                (gamma(m, 1, Orientation::Zigzag, Sides::Free) - 1.0 / m as f64).abs() < 1e-10,
                "m {m}"
            );
        }
        // Across the current: m + 1 rungs in parallel.
        for m in [2, 5, 8] {
            assert!(
                (gamma(m, 1, Orientation::Armchair, Sides::Free) - (m + 1) as f64).abs() < 1e-10,
                "m {m}"
            );
        }
    }

    #[test]
    fn all_bonds_kept_is_the_uniform_network() {
        let s = Session::get().unwrap();
        let net = Network {
            cells_along: 4,
            cells_across: 3,
            orientation: Orientation::Zigzag,
            sides: Sides::Free,
        };
        let uniform = conductance(&s, &net.graph()).unwrap();
        let (mean, se) = random_conductance(&s, &net, 1.0, 3, 7).unwrap();
        assert!((mean - uniform).abs() < 1e-10 * uniform && se < 1e-10);
    }
}
