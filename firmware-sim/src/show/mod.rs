//! What a flight shows: the tables and JSON ([`report`]), the figures ([`plots`], drawn by [`draw`]), with
//! their numbers rounded by [`numbers`], the review
//! page ([`review`]) and the telemetry log a ground station opens ([`tlog`]).

pub mod draw;
pub mod numbers;
pub mod plots;
pub mod report;
pub mod review;
pub mod tlog;
