//! The figures of a mesh against a phantom's truth: the library's
//! [`ctmesh::phantom::accuracy`], which `ctmesh demo` and the job report print too.

// Not every test crate that includes `common` uses them.
#[allow(unused_imports)]
pub use ctmesh::phantom::accuracy::*;
