//! What a flight shows: the tables and JSON ([`report`]), the figures ([`plots`]), the review
//! page ([`review`]) and the telemetry log a ground station opens ([`tlog`]).

pub mod plots;
pub mod report;
pub mod review;
pub mod tlog;
