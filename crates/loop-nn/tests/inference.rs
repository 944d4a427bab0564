//! The slice inference path: same values as the autograd path, and no allocation once warm.

#[path = "it/common/mod.rs"]
mod common;
use candle_core::Device;
use common::*;
use loop_nn::{Activation, EnsembleMlp, InferenceWorkspace, Mlp, init_rng};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn ensemble_infer_matches_forward_and_does_not_allocate_when_warm() {
    let mut rng = init_rng(1);
    let net = EnsembleMlp::new(
        5,
        &[23, 64, 64, 36],
        Activation::Silu,
        Activation::Identity,
        &Device::Cpu,
        &mut rng,
    )
    .unwrap();
    let rows = 300;
    let x = randn(&[5, rows, 23], 2);
    let xs = flat(&x);
    let mut out = vec![0f32; 5 * rows * 36];
    let mut ws = InferenceWorkspace::for_ensemble(&net, rows);
    net.infer(&xs, rows, false, &mut out, &mut ws).unwrap();
    let expect = flat(&net.forward(&x).unwrap());
    assert_close("infer vs forward", &out, &expect, 1e-6, 1e-6);
    let generic_expect = generic(|| flat(&net.forward(&x).unwrap()));
    assert_close(
        "infer vs generic forward",
        &out,
        &generic_expect,
        1e-5,
        1e-5,
    );

    // Shared input rows.
    let x2 = randn(&[rows, 23], 3);
    let xs2 = flat(&x2);
    net.infer(&xs2, rows, true, &mut out, &mut ws).unwrap();
    assert_close(
        "shared infer vs forward",
        &out,
        &flat(&net.forward(&x2).unwrap()),
        1e-6,
        1e-6,
    );

    // Warm: loop-nn's own code allocates nothing per call. The `gemm` crate (0.19) heap-allocates
    // its packing scratch inside every matmul call (at most 2 blocks), which its API does not let
    // a caller provide; so the bound is 2 per matmul: layers x members x row chunks. (This test
    // binary holds only this test, so the counter sees only this thread and the pool's workers.)
    net.infer(&xs, rows, false, &mut out, &mut ws).unwrap();
    let ws_cap = ws.capacity();
    let before = ALLOCS.load(Ordering::SeqCst);
    let calls = 10;
    for _ in 0..calls / 2 {
        net.infer(&xs, rows, false, &mut out, &mut ws).unwrap();
        net.infer(&xs2, rows, true, &mut out, &mut ws).unwrap();
    }
    let allocs = ALLOCS.load(Ordering::SeqCst) - before;
    let matmuls_per_call = 3 * 5 * rayon::current_num_threads();
    assert!(
        allocs <= calls * 2 * matmuls_per_call,
        "the warm inference path allocated {allocs} times in {calls} calls"
    );
    assert_eq!(ws.capacity(), ws_cap, "the workspace grew");

    // A smaller batch reuses the same workspace.
    let small = 10;
    let mut out_small = vec![0f32; 5 * small * 36];
    net.infer(&xs[..5 * small * 23], small, false, &mut out_small, &mut ws)
        .unwrap();
    // (rows of member e of the small batch are the first rows of the flat slice, member-major)
    let xsm =
        candle_core::Tensor::from_vec(xs[..5 * small * 23].to_vec(), (5, small, 23), &Device::Cpu)
            .unwrap();
    assert_close(
        "small batch",
        &out_small,
        &flat(&net.forward(&xsm).unwrap()),
        1e-6,
        1e-6,
    );

    // Wrong sizes are errors, not panics.
    assert!(
        net.infer(&xs[..10], rows, false, &mut out, &mut ws)
            .is_err()
    );

    // The Mlp's slice path too.
    let mlp = Mlp::new(
        &[23, 32, 4],
        Activation::Tanh,
        Activation::Identity,
        &Device::Cpu,
        &mut rng,
    )
    .unwrap();
    let mut o = vec![0f32; rows * 4];
    mlp.infer(&xs2, rows, &mut o, &mut ws).unwrap();
    assert_close(
        "mlp infer",
        &o,
        &flat(&mlp.forward(&x2).unwrap()),
        1e-6,
        1e-6,
    );
}
