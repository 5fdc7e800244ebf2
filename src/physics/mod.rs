//! The discrete physics: the Stokes-type operator on the MAC grid, and what builds its
//! coefficients for a scene (rigid bodies by penalisation).

pub mod contact;
pub mod interface;
pub mod refmap;
pub mod rigid;
pub mod slab;
pub mod solid;
pub mod stokes;
pub mod tether;
pub mod transport;
