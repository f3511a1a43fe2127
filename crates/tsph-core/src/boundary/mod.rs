//! Boundaries: the conditions on the real particles ([`conditions`]), the
//! mirror images across sides ([`mirror`]) and the plan that compiles the
//! groups once for the step ([`BoundaryPlan`]). A new condition kind
//! touches this folder only.

mod conditions;
pub mod mirror;
mod plan;

pub use conditions::{
    BoundaryError, BoundaryGroup, Condition, Constraints, Profile, Selection, profile_weight,
    select,
};
pub use plan::{BoundaryPlan, ImagePlan, OffsetTerm, PlanError};
