//! The lock-step rule's numbers, shared by the device side (the virtual
//! device's gate, `sledge_virtual::lockstep`, which documents the rule) and
//! every host that keeps it (the link, the runner, the in-process sweeps),
//! so the two ends cannot disagree.

/// Ticks the device may run past the host's anchor, and so the ticks
/// between the one a host decided on and the one its command lands at
/// (32 ms of device time; a real board's host answers in 2-4 ticks: the
/// UART's 1-3 periods and the host's own turn). It must exceed the UART's
/// delay plus [`LOCKSTEP_GRANT_EVERY_TICKS`], or a device held at the lead
/// would wait for a Ping the host cannot send before it reads the next tick.
pub const LOCKSTEP_LEAD_TICKS: u32 = 8;

/// Ticks read between the lock-stepped host's Pings.
pub const LOCKSTEP_GRANT_EVERY_TICKS: u32 = 2;

/// Ticks between the Pings the device's gate hands to the core (the move
/// watchdog's heartbeat, as a host that is not lock-stepped sends it); the
/// others only move the anchor.
pub const CORE_PING_EVERY_TICKS: u32 = 25;

/// Ticks a host grants after a stop it sends while nobody reads, so the
/// answer leaves the device's UART (100 ms of device time).
pub const LOCKSTEP_STOP_GRANT_TICKS: u32 = 25;
