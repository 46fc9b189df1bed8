//! Run-time choice of instruction set for the hottest kernels of Step 1 and of the volume
//! reader (METHOD.md Step 1: the gradient rows, the non-maximum suppression's trilinear
//! gradient, the Catmull-Rom gradient; the sample decoding).
//!
//! [`kernel!`] compiles a function twice: for the target's baseline (SSE2 on x86-64) and,
//! on x86-64, for AVX2, which is chosen at run time where the CPU has it. The kernels are
//! written lane by lane in plain IEEE arithmetic — no fused multiply-add, no reassociation,
//! neither of which Rust does on its own — so both give the same results to the bit; AVX2
//! does four f64 lanes (eight f32) to an instruction where SSE2 does two (four).
//! [`force_portable`] makes every kernel take the baseline code, so that tests can check
//! that bit-equality.

use std::sync::atomic::{AtomicBool, Ordering};

static PORTABLE: AtomicBool = AtomicBool::new(false);

/// With `true`, every kernel runs its baseline code whatever the CPU has (for tests and
/// for comparing the two).
pub fn force_portable(on: bool) {
    PORTABLE.store(on, Ordering::Relaxed);
}

/// Whether the kernels run their AVX2 code.
#[inline]
pub fn avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        !PORTABLE.load(Ordering::Relaxed) && std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Defines a function whose body is compiled for the baseline and for AVX2 (see the module
/// docs); arguments must be plain identifiers. What the body calls is compiled with AVX2
/// only where it is inlined, so its helpers are `#[inline(always)]`.
macro_rules! kernel {
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident ( $($arg:ident : $ty:ty),* $(,)? ) $(-> $ret:ty)? $body:block
    ) => {
        $(#[$meta])*
        #[inline]
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2")]
            fn avx2($($arg: $ty),*) $(-> $ret)? {
                body($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            if $crate::simd::avx2() {
                // SAFETY: the CPU reports AVX2 (`simd::avx2`).
                return unsafe { avx2($($arg),*) };
            }
            body($($arg),*)
        }
    };
}
pub(crate) use kernel;
