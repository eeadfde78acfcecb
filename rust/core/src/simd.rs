//! Run-time dispatch of the kernels compiled twice, for the baseline target and for AVX2.

/// A kernel compiled for the baseline target and for AVX2 (picked at run time), from one
/// signature and body:
///
/// ```ignore
/// avx2_kernel! {
///     /// Docs of the public entry.
///     pub(crate) fn name / name_impl(a: &[f64], n: usize) -> Vec<f64> {
///         // the body
///     }
/// }
/// ```
///
/// generates `name`, which calls a `#[target_feature(enable = "avx2")]` twin when the CPU
/// has AVX2 and `name_impl` otherwise, and `name_impl`, `#[inline(always)]` with the body, so
/// the twin is the body compiled with AVX2 enabled (and callable from other kernels' bodies, to
/// be inlined into their twins). Arguments are plain identifiers (destructure in the body).
///
/// The twins add no FMA: the same operations in the same order, so both give the same bits
/// (each kernel's tests compare them, or the kernel against its scalar form).
macro_rules! avx2_kernel {
    ($(
        $(#[$attr:meta])*
        $vis:vis fn $name:ident / $imp:ident ($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)?
        $body:block
    )*) => {$(
        $(#[$attr])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            if std::is_x86_feature_detected!("avx2") {
                #[target_feature(enable = "avx2")]
                unsafe fn avx2($($arg: $ty),*) $(-> $ret)? {
                    $imp($($arg),*)
                }
                // SAFETY: the CPU has AVX2 (no FMA: the same operations, the same bits).
                return unsafe { avx2($($arg),*) };
            }
            $imp($($arg),*)
        }

        #[doc = concat!("The body of [`", stringify!($name), "`], inlined into each encoding.")]
        #[inline(always)]
        fn $imp($($arg: $ty),*) $(-> $ret)? $body
    )*};
}

pub(crate) use avx2_kernel;
