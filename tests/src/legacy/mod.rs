//! firmware-core's identification as it was before the dual-simplex rework (issue 13),
//! kept as an oracle: new bounds are compared with the ones this code computed.
pub mod lp;
pub mod smid;
