//! Workloads of dynode-autodiff: matmul throughput on the MLP shapes, `nn_onestep_b128`.

use super::{Measurement, Workload};

pub fn workloads() -> Vec<Workload> {
    Vec::new()
}
