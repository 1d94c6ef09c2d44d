//! Input files: typed structs from JSON, with errors that name the field path, the
//! value and the allowed range.

pub mod contact_cases;
pub mod json;
pub mod scene;
