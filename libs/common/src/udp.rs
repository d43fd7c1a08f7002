//! UDP datagrams with the kernel's receive time on the pipeline's clock.
//!
//! With `SO_TIMESTAMPNS` on a socket ([`enable_receive_stamps`]) the kernel stamps each datagram
//! when it queues it on the socket (on loopback: inside the sender's `sendto`), before any
//! reader wakes up. [`recv_stamped`] reads one datagram with `recvmsg`, takes the stamp from its
//! control message ([`stamp_of`]) and carries it from CLOCK_REALTIME (the only clock the kernel
//! stamps in) onto CLOCK_MONOTONIC ([`realtime_to_monotonic`]), so it compares with [`now_ns`]
//! in every process. The cost over a plain `recv_from` is the control message's parse and three
//! vDSO clock reads.

use crate::now_ns;
use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV4, SocketAddrV6};
use std::os::fd::AsRawFd;

/// One datagram read by [`recv_stamped`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamped {
    /// Its length in the buffer.
    pub len: usize,
    /// The sender (`None` only for an address family other than IPv4 and IPv6).
    pub from: Option<SocketAddr>,
    /// When the kernel received it, CLOCK_MONOTONIC ns (`None`: the socket gave no stamp).
    pub kernel_ns: Option<u64>,
}

impl Stamped {
    /// The receive time: the kernel's stamp, or now when the socket gave none.
    pub fn receive_ns(&self) -> u64 {
        self.kernel_ns.unwrap_or_else(now_ns)
    }
}

/// Turns on `SO_TIMESTAMPNS` (the kernel's receive time of each datagram) on a socket.
pub fn enable_receive_stamps(s: &impl AsRawFd) -> std::io::Result<()> {
    let on: libc::c_int = 1;
    // SAFETY: setsockopt on an open socket with a c_int option value of the right size.
    let rc = unsafe {
        libc::setsockopt(
            s.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_TIMESTAMPNS,
            (&on as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

fn clock(id: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own; both clocks exist on Linux.
    unsafe { libc::clock_gettime(id, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// A CLOCK_REALTIME time of the recent past (a kernel stamp) on CLOCK_MONOTONIC: now on the
/// monotonic clock less how long ago it was on the realtime one. Only the clocks' drift since the
/// stamp (ppm of microseconds) enters. A step of the realtime clock between the stamp and this
/// call (a VM's clock being set) is not seen; a stamp that it puts more than a second back or
/// in the future is taken as now.
pub fn realtime_to_monotonic(real_ns: u64) -> u64 {
    let m0 = now_ns();
    let real = clock(libc::CLOCK_REALTIME);
    let m1 = now_ns();
    let mono = m0 + (m1 - m0) / 2;
    match real.checked_sub(real_ns) {
        Some(ago) if ago < 1_000_000_000 => mono - ago.min(mono),
        _ => mono,
    }
}

/// The `SCM_TIMESTAMPNS` stamp (CLOCK_REALTIME ns) among the control messages of a header that
/// `recvmsg` filled, `None` when there is none.
pub fn stamp_of(msg: &libc::msghdr) -> Option<u64> {
    let mut stamp = None;
    // SAFETY: the CMSG macros walk the control buffer of `msg`, bounded by msg_controllen;
    // SCM_TIMESTAMPNS carries one timespec, read unaligned.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(msg);
        while !c.is_null() {
            if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                let ts = std::ptr::read_unaligned(libc::CMSG_DATA(c) as *const libc::timespec);
                stamp = Some(ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64);
            }
            c = libc::CMSG_NXTHDR(msg, c);
        }
    }
    stamp
}

fn socket_addr(a: &libc::sockaddr_storage) -> Option<SocketAddr> {
    match a.ss_family as libc::c_int {
        libc::AF_INET => {
            // SAFETY: the family says the storage holds a sockaddr_in.
            let a = unsafe { &*(a as *const libc::sockaddr_storage).cast::<libc::sockaddr_in>() };
            Some(SocketAddr::V4(SocketAddrV4::new(
                Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr)),
                u16::from_be(a.sin_port),
            )))
        }
        libc::AF_INET6 => {
            // SAFETY: the family says the storage holds a sockaddr_in6.
            let a = unsafe { &*(a as *const libc::sockaddr_storage).cast::<libc::sockaddr_in6>() };
            Some(SocketAddr::V6(SocketAddrV6::new(
                Ipv6Addr::from(a.sin6_addr.s6_addr),
                u16::from_be(a.sin6_port),
                a.sin6_flowinfo,
                a.sin6_scope_id,
            )))
        }
        _ => None,
    }
}

/// Reads one datagram into `buf` with `recvmsg(flags)` (0: as the socket's blocking mode and
/// timeout say; `libc::MSG_DONTWAIT`: never waits), with its sender and its kernel receive time
/// on CLOCK_MONOTONIC when the socket stamps ([`enable_receive_stamps`]).
pub fn recv_stamped(
    s: &impl AsRawFd,
    buf: &mut [u8],
    flags: libc::c_int,
) -> std::io::Result<Stamped> {
    let mut iov = libc::iovec {
        iov_base: buf.as_mut_ptr().cast(),
        iov_len: buf.len(),
    };
    // room for one SCM_TIMESTAMPNS control message, u64-aligned
    let mut control = [0u64; 8];
    // SAFETY: plain data; all-zero is a valid (empty) value of each.
    let mut from: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
    // SAFETY: as above.
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_name = (&mut from as *mut libc::sockaddr_storage).cast();
    msg.msg_namelen = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.as_mut_ptr().cast();
    msg.msg_controllen = std::mem::size_of_val(&control) as _;
    // SAFETY: the header points at `from`, `iov` (into `buf`) and `control`, all live for the call.
    let n = unsafe { libc::recvmsg(s.as_raw_fd(), &mut msg, flags) };
    if n < 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(Stamped {
        len: n as usize,
        from: socket_addr(&from),
        kernel_ns: stamp_of(&msg).map(realtime_to_monotonic),
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use std::net::UdpSocket;

    #[test]
    fn the_stamp_is_found_among_the_control_messages() {
        // a control buffer as the kernel fills it: SCM_TIMESTAMPNS with 12.000000345 s
        let mut control = [0u64; 8];
        // SAFETY: plain data; all-zero is an empty header.
        let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
        msg.msg_control = control.as_mut_ptr().cast();
        msg.msg_controllen = std::mem::size_of_val(&control) as _;
        assert_eq!(
            stamp_of(&msg),
            None,
            "an all-zero control buffer holds no stamp"
        );
        let ts = libc::timespec {
            tv_sec: 12,
            tv_nsec: 345,
        };
        // SAFETY: the header's control buffer has room for one timespec control message.
        unsafe {
            let len = libc::CMSG_LEN(std::mem::size_of::<libc::timespec>() as u32);
            msg.msg_controllen =
                libc::CMSG_SPACE(std::mem::size_of::<libc::timespec>() as u32) as _;
            let c = libc::CMSG_FIRSTHDR(&msg);
            (*c).cmsg_level = libc::SOL_SOCKET;
            (*c).cmsg_type = libc::SCM_TIMESTAMPNS;
            (*c).cmsg_len = len as _;
            std::ptr::write_unaligned(libc::CMSG_DATA(c).cast::<libc::timespec>(), ts);
        }
        assert_eq!(stamp_of(&msg), Some(12_000_000_345));
        // another control message is not a stamp
        // SAFETY: the first control message was written above.
        unsafe { (*libc::CMSG_FIRSTHDR(&msg)).cmsg_type = libc::SCM_RIGHTS };
        assert_eq!(stamp_of(&msg), None);
    }

    #[test]
    fn realtime_stamps_land_on_the_monotonic_clock() {
        let before = now_ns();
        let t = realtime_to_monotonic(clock(libc::CLOCK_REALTIME) - 2_000_000);
        let after = now_ns();
        assert!(t + 2_000_000 >= before && t + 2_000_000 <= after + 1_000);
        // a stamp from a stepped clock (the future, or long ago) is taken as now
        let t = realtime_to_monotonic(clock(libc::CLOCK_REALTIME) + 5_000_000_000);
        assert!(t >= after);
        let t = realtime_to_monotonic(1);
        assert!(t >= after);
    }

    #[test]
    fn a_loopback_datagram_carries_its_kernel_receive_time() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        enable_receive_stamps(&rx).unwrap();
        let mut buf = [0u8; 64];
        assert!(
            recv_stamped(&rx, &mut buf, libc::MSG_DONTWAIT).is_err(),
            "nothing queued"
        );
        // stamped in the send (loopback), not at the read 20 ms later (the clocks are read at
        // different instants: a few microseconds either side). A VM's realtime clock may be
        // stepped between the send and the read, and the stamp is then taken as the read: so
        // one of three tries must show the send
        let mut stamped_at_send = 0;
        for _ in 0..3 {
            let before = now_ns();
            tx.send_to(b"frame", rx.local_addr().unwrap()).unwrap();
            let sent = now_ns();
            std::thread::sleep(std::time::Duration::from_millis(20));
            let got = recv_stamped(&rx, &mut buf, 0).unwrap();
            let read = now_ns();
            assert_eq!(&buf[..got.len], b"frame");
            assert_eq!(got.from, Some(tx.local_addr().unwrap()));
            let k = got.kernel_ns.expect("a stamp");
            assert!(k + 50_000 >= before && k <= read, "{before} {k} {read}");
            assert_eq!(got.receive_ns(), k);
            if k <= sent + 50_000 {
                stamped_at_send += 1;
            }
        }
        assert!(stamped_at_send > 0, "the stamps were all the reads'");
        let sent = now_ns();
        // without the option: no stamp, the receive time is the read
        let plain = UdpSocket::bind("127.0.0.1:0").unwrap();
        tx.send_to(b"x", plain.local_addr().unwrap()).unwrap();
        let got = recv_stamped(&plain, &mut buf, 0).unwrap();
        assert_eq!(got.kernel_ns, None);
        assert!(got.receive_ns() >= sent);
    }
}
