//! The numbers the models compute with: the [`Scalar`](scalar::Scalar) trait, forward-mode
//! [`Dual`](dual::Dual) numbers for exact Jacobians, 3-vectors and ZYX rotations, and the dense kernels of
//! the NMPC's Riccati recursion (its tiled products, with their SIMD path, in [`gemm`]).

pub mod dual;
pub mod flops;
pub mod gemm;
pub mod linalg;
pub mod rotation;
pub mod scalar;
pub mod vec3;
