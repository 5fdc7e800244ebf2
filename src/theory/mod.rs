//! The paper's theory ("Theoretical Model"): a lubrication channel with Winkler walls, honeycomb
//! resistor networks in bus-bar geometry, the effective medium of random networks, and the
//! harmonic-mean homogenisation to the whole bed. `softbed theory` prints and writes it.

pub mod channel;
pub mod homogenisation;
pub mod network;

use crate::petsc::{Result, Session};
use network::{Network, Orientation, Sides};
use serde::Serialize;

#[derive(Debug, Clone, Serialize)]
pub struct ChannelRow {
    pub beta: f64,
    /// f(beta) of the paper (gap change p / kappa).
    pub f: f64,
    /// K / K(0) = 12 f(beta): the permeability relative to the rigid channel, the theory curve of
    /// k / K_t against beta.
    pub k_over_rigid: f64,
    /// The same from a numerical integration of the lubrication ODE (shooting).
    pub k_over_rigid_ode: f64,
    /// Each wall moving by p / kappa: 12 f(2 beta).
    pub k_over_rigid_each_wall: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct NetworkRow {
    pub network: Network,
    /// Effective conductance between the bars in units of one bond's: gamma.
    pub gamma: f64,
    /// C = gamma (3/8)^3 (L/W) with the paper's L/W = 1.125.
    pub c: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct RandomRow {
    /// Probability that a bond keeps its conductance (otherwise it is shorted).
    pub p: f64,
    /// Direct solves: mean effective conductance over realisations, relative to the uniform
    /// network, and its standard error.
    pub direct: f64,
    pub direct_stderr: f64,
    /// Effective-medium estimate g_m / g (z = 3).
    pub effective_medium: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct HomogenisationRow {
    pub mean_porosity: f64,
    pub sd_porosity: f64,
    pub beta: f64,
    /// Harmonic mean over the Gaussian, and the leading order K_L(<Phi_L>), with C as published.
    pub k_harmonic: f64,
    pub k_leading: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct TheoryReport {
    pub channel: Vec<ChannelRow>,
    pub networks: Vec<NetworkRow>,
    pub gamma_as_published: f64,
    pub c_as_published: f64,
    pub random: Vec<RandomRow>,
    pub homogenisation: Vec<HomogenisationRow>,
}

/// The beta grid of the tables: 0, then log-spaced from 0.01 to 100.
pub fn beta_grid() -> Vec<f64> {
    std::iter::once(0.0)
        .chain((0..=40).map(|k| 10f64.powf(-2.0 + k as f64 * 0.1)))
        .collect()
}

pub fn report(session: &Session) -> Result<TheoryReport> {
    let (h0, kappa, mu, l) = (1.0, 1.0, 1.0, 1.0);
    let channel = beta_grid()
        .into_iter()
        .map(|beta| {
            let rigid = channel::permeability(h0, 0.0, channel::Walls::GapChange);
            let ode = if beta > 0.0 {
                channel::permeability_by_shooting(
                    h0,
                    kappa,
                    beta * kappa * h0,
                    l,
                    mu,
                    channel::Walls::GapChange,
                    1e-11,
                )
            } else {
                rigid
            };
            ChannelRow {
                beta,
                f: channel::f(beta),
                k_over_rigid: channel::permeability(h0, beta, channel::Walls::GapChange) / rigid,
                k_over_rigid_ode: ode / rigid,
                k_over_rigid_each_wall: channel::permeability(h0, beta, channel::Walls::EachWall)
                    / rigid,
            }
        })
        .collect();
    let mut networks = Vec::new();
    for orientation in [Orientation::Zigzag, Orientation::Armchair] {
        for sides in [Sides::Free, Sides::Periodic] {
            let net = Network {
                cells_along: 8,
                cells_across: 9,
                orientation,
                sides,
            };
            let gamma = network::conductance(session, &net.graph())?;
            let c = homogenisation::c_constant(gamma, homogenisation::L_OVER_W_AS_PUBLISHED);
            networks.push(NetworkRow {
                network: net,
                gamma,
                c,
            });
        }
    }
    let base = Network {
        cells_along: 8,
        cells_across: 9,
        orientation: Orientation::Zigzag,
        sides: Sides::Free,
    };
    let uniform = network::conductance(session, &base.graph())?;
    let mut random = Vec::new();
    for p in [1.0, 0.95, 0.9, 0.8, 0.7] {
        let (mean, se) = network::random_conductance(session, &base, p, 200, 1)?;
        random.push(RandomRow {
            p,
            direct: mean / uniform,
            direct_stderr: se / uniform,
            effective_medium: network::effective_medium(1.0, p, 3.0),
        });
    }
    let c = homogenisation::C_AS_PUBLISHED;
    let homogenisation = [
        (0.42, 0.0, 1.0),
        (0.42, 0.03, 1.0),
        (0.42, 0.06, 1.0),
        (0.42, 0.06, 10.0),
    ]
    .into_iter()
    .map(|(m, s, beta)| HomogenisationRow {
        mean_porosity: m,
        sd_porosity: s,
        beta,
        k_harmonic: homogenisation::harmonic_mean(c, 0.22, m, s, beta, 4000),
        k_leading: homogenisation::sub_domain_permeability(c, 0.22, m, beta),
    })
    .collect();
    Ok(TheoryReport {
        channel,
        networks,
        gamma_as_published: homogenisation::GAMMA_AS_PUBLISHED,
        c_as_published: homogenisation::C_AS_PUBLISHED,
        random,
        homogenisation,
    })
}
