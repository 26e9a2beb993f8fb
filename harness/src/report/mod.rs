//! What runs leave behind: CSV logs and tables, and figures (SVG + PNG).

pub mod csvlog;
pub mod plots;
