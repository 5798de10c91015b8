//! The serial port's low-latency mode (`ASYNC_LOW_LATENCY` through
//! `TIOCSSERIAL`, what `setserial /dev/ttyUSB0 low_latency` does).
//!
//! USB–serial adapters hold received bytes until a packet fills or their
//! latency timer expires (FTDI: 16 ms by default); the tty layer may defer
//! pushing them to the reader too. With the flag set, the ftdi_sio driver
//! lowers the adapter's latency timer to 1 ms and the tty layer hands bytes
//! over at once, so a reply's last byte reaches the driver within ~1 ms of
//! the wire instead of up to 16 ms later (README "Running on the robot").

use std::io;
use std::os::fd::RawFd;

/// `ASYNC_LOW_LATENCY` of `linux/tty_flags.h`.
const ASYNC_LOW_LATENCY: libc::c_int = 1 << 13;

/// `struct serial_struct` of `linux/serial.h` (the layout `TIOCGSERIAL`
/// fills and `TIOCSSERIAL` reads).
#[repr(C)]
#[derive(Debug, Clone, Copy)]
struct SerialStruct {
    kind: libc::c_int,
    line: libc::c_int,
    port: libc::c_uint,
    irq: libc::c_int,
    flags: libc::c_int,
    xmit_fifo_size: libc::c_int,
    custom_divisor: libc::c_int,
    baud_base: libc::c_int,
    close_delay: libc::c_ushort,
    io_type: libc::c_char,
    reserved_char: [libc::c_char; 1],
    hub6: libc::c_int,
    closing_wait: libc::c_ushort,
    closing_wait2: libc::c_ushort,
    iomem_base: *mut libc::c_uchar,
    iomem_reg_shift: libc::c_ushort,
    port_high: libc::c_uint,
    iomap_base: libc::c_ulong,
}

/// Sets (or clears) the low-latency flag of the serial port `fd`. A port
/// that has no such setting (a pty, some adapters) is an `Err` the caller
/// reports once.
pub fn set_low_latency(fd: RawFd, on: bool) -> io::Result<()> {
    // SAFETY: SerialStruct is plain data (the pointer field is only copied
    // back to the kernel, never dereferenced here); zeroed is a valid value.
    let mut s: SerialStruct = unsafe { std::mem::zeroed() };
    // SAFETY: TIOCGSERIAL writes one serial_struct into `s`, which has its layout.
    if unsafe { libc::ioctl(fd, libc::TIOCGSERIAL, &mut s as *mut SerialStruct) } != 0 {
        return Err(io::Error::last_os_error());
    }
    let flags = if on { s.flags | ASYNC_LOW_LATENCY } else { s.flags & !ASYNC_LOW_LATENCY };
    if flags == s.flags {
        return Ok(());
    }
    s.flags = flags;
    // SAFETY: TIOCSSERIAL reads one serial_struct from `s`.
    if unsafe { libc::ioctl(fd, libc::TIOCSSERIAL, &s as *const SerialStruct) } != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_layout_is_the_kernels() {
        // linux/serial.h on 64-bit: 72 bytes.
        assert_eq!(std::mem::size_of::<SerialStruct>(), 72);
    }

    #[test]
    fn a_pty_has_no_low_latency_setting_and_says_so() {
        let pty = nix::pty::openpty(None, None).expect("openpty");
        use std::os::fd::AsRawFd;
        assert!(set_low_latency(pty.slave.as_raw_fd(), true).is_err());
    }
}
