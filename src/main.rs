//! The `dme` command: parse arguments, dispatch to the library, report errors.

mod cli;

use std::process::ExitCode;

/// mimalloc keeps freed pages for the next allocation of the same size, where glibc returns
/// large blocks to the kernel and faults them in again: the edge solves and the likelihood
/// allocate many image-sized buffers (docs/DESIGN.md §12).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// mimalloc's `mi_option_purge_delay` (libmimalloc-sys names the options on either side of it,
/// 14 and 16, but not this one).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// Keep freed pages for the process's lifetime instead of returning them to the kernel after a
/// second: a large photograph's tiles free and allocate image-sized buffers for minutes, and
/// each was faulted in and zeroed again (docs/DESIGN.md §12). The peak stays that of the
/// buffers alive at once, and the pages they leave.
fn keep_freed_pages() {
    // SAFETY: sets one of mimalloc's options, before any other thread exists.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) }
}

fn main() -> ExitCode {
    keep_freed_pages();
    cli::main()
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_purge_delay_option_is_the_one_set() {
        // Its default is 1000 ms in the mimalloc built (unless the environment sets it).
        if std::env::var_os("MIMALLOC_PURGE_DELAY").is_none() {
            // SAFETY: reads one of mimalloc's options.
            let delay = unsafe { libmimalloc_sys::mi_option_get(super::MI_OPTION_PURGE_DELAY) };
            assert_eq!(delay, 1000);
        }
        super::keep_freed_pages();
        // SAFETY: as above.
        let delay = unsafe { libmimalloc_sys::mi_option_get(super::MI_OPTION_PURGE_DELAY) };
        assert_eq!(delay, -1);
    }
}
