//! Software prefetch for the contact stage's random reads (docs/ENGINES.md, "Memory
//! order"): the partners' records in the pair loop and the partner loads in the gather.

/// Asks the cache for every line of element `index` of `array` (a byte each 64, and
/// the last), for a read that comes a little later. A hint only: it reads nothing and
/// cannot fault, so the address needs no bounds check (it is in bounds besides).
#[inline(always)]
pub fn prefetch_element<T>(array: &[T], index: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let first = array.as_ptr().wrapping_add(index).cast::<i8>();
        let size = std::mem::size_of::<T>();
        // SAFETY: SSE is part of the x86_64 baseline, and a prefetch neither reads nor
        // faults, whatever the address.
        let line = |offset: usize| unsafe {
            _mm_prefetch::<_MM_HINT_T0>(first.wrapping_add(offset));
        };
        for offset in (0..size).step_by(64) {
            line(offset);
        }
        line(size - 1);
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (array, index);
}
