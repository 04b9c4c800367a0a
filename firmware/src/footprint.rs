//! What the firmware takes of the board: flash and static RAM from the
//! linker's section symbols (cortex-m-rt's link.x), and the stack's
//! high-water mark from a pattern painted below the stack pointer at start
//! and found untouched at the end.

use cortex_m_semihosting::hprintln;

/// A word the program is unlikely to write.
const PAINT: u32 = 0x5a5a_c3c3;
/// Left unpainted below the stack pointer, for `paint_stack`'s own frame.
const MARGIN: usize = 256;

extern "C" {
    static __erodata: u8;
    static __sdata: u8;
    static __edata: u8;
    static _ram_start: u8;
    static _stack_end: u8;
    static _stack_start: u8;
}

fn addr(symbol: &u8) -> usize {
    symbol as *const u8 as usize
}

/// Paints the free stack, from the end of the static data up to just below
/// the stack pointer: first thing at start, and again before the part of
/// the program to measure.
#[inline(never)]
pub fn paint_stack() {
    let sp = cortex_m::register::msp::read() as usize;
    // SAFETY: the words from `_stack_end` to below the stack pointer belong
    // to no static and to no live frame; the stack grows down into them.
    unsafe {
        let mut p = addr(&_stack_end) as *mut u32;
        while (p as usize) < sp - MARGIN {
            p.write_volatile(PAINT);
            p = p.add(1);
        }
    }
}

/// The deepest the stack has been since [`paint_stack`].
pub fn stack_high_water() -> usize {
    // SAFETY: reads the painted words, which are plain memory.
    unsafe {
        let mut p = addr(&_stack_end) as *const u32;
        while (p as usize) < addr(&_stack_start) && p.read_volatile() == PAINT {
            p = p.add(1);
        }
        addr(&_stack_start) - p as usize
    }
}

/// Prints the footprint as one line of JSON: flash (code, constants, the
/// embedded bundle of `bundle_bytes` and the data's initial values), static
/// RAM (of which `packed_bytes` the packed networks), and the stack's
/// high-water marks at start (`start_stack`) and since the last paint.
pub fn report(bundle_bytes: usize, packed_bytes: usize, start_stack: usize) {
    // SAFETY: only the symbols' addresses are taken.
    let (flash, ram) = unsafe {
        (
            addr(&__erodata) + addr(&__edata) - addr(&__sdata),
            addr(&_stack_end) - addr(&_ram_start),
        )
    };
    hprintln!(
        "footprint {{\"flash_bytes\":{},\"bundle_bytes\":{},\"static_ram_bytes\":{},\"packed_network_bytes\":{},\"start_stack_bytes\":{},\"decision_stack_bytes\":{}}}",
        flash,
        bundle_bytes,
        ram,
        packed_bytes,
        start_stack,
        stack_high_water()
    );
}
