//! tmp
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};
pub fn mm(dst: &mut [f32], a: &[f32], b: &[f32], m: usize, k: usize, n: usize) {
    let a = MatRef::from_row_major_slice(a, m, k);
    let b = MatRef::from_row_major_slice(b, k, n);
    let d = MatMut::from_row_major_slice_mut(dst, m, n);
    matmul(d, Accum::Replace, a, b.transpose().transpose(), 1.0f32, Par::Seq);
}
