//! Issue 12, peers under abuse: 100,000 datagrams (garbage, truncated
//! frames, oversized) from 10,000 source ports while the vehicle hovers. The
//! real GCS keeps its place in the peer table, its commands are ACKed within
//! 50 ms (p99, `--speed 1`), memory grows by less than 5 MB, and the
//! malformed datagrams are counted per peer and reported by STATUSTEXT.

mod common;

use std::net::UdpSocket;
use std::time::{Duration, Instant};

use common::*;
use mavlink::dialects::common::*;

fn rss_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        })
        .unwrap_or(0)
}

#[test]
fn a_spoofed_port_flood_neither_evicts_nor_delays_the_gcs() {
    let (h, addr) = start(1.0);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    let arm = c.arm();
    assert_eq!(arm.result, MavResult::MAV_RESULT_ACCEPTED);
    let to = c.command_long(MavCmd::MAV_CMD_NAV_TAKEOFF, [NAN; 7]);
    assert_eq!(to.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(wait_status(&h, &mut c, Duration::from_secs(20), |s| s
        .in_air
        && s.truth.pos_enu.z > 2.0));
    let rss0 = rss_kb();

    let flood = std::thread::spawn(move || {
        let mut sent = 0u64;
        let junk: Vec<u8> = (0..120u8).map(|b| b.wrapping_mul(37)).collect();
        // A frame start whose length points past the end, and an oversized one.
        let truncated = [0xFD, 200, 0, 0, 1, 1, 1, 0, 0, 0, 1, 2, 3];
        let big = vec![0x55u8; 6000];
        for _batch in 0..20 {
            let socks: Vec<UdpSocket> = (0..500)
                .filter_map(|_| UdpSocket::bind("127.0.0.1:0").ok())
                .collect();
            for round in 0..10 {
                for (k, s) in socks.iter().enumerate() {
                    let d: &[u8] = match (k + round) % 10 {
                        0 => &big,
                        1 | 2 => &truncated,
                        _ => &junk,
                    };
                    if s.send_to(d, addr).is_ok() {
                        sent += 1;
                    }
                }
                // 10,000 datagrams a second: the flood lasts 10 s.
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        sent
    });

    // Meanwhile the GCS commands, one every 20 ms.
    let mut lat = Vec::new();
    let t0 = Instant::now();
    while !flood.is_finished() || t0.elapsed() < Duration::from_secs(1) {
        let t = Instant::now();
        c.send(&command_long_msg(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [245.0, 1e6, 0.0, 0.0, 0.0, 0.0, 0.0],
            0,
        ));
        let got = c.wait(Duration::from_secs(1), |m| match m {
            MavMessage::COMMAND_ACK(a) if a.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                Some(())
            }
            _ => None,
        });
        lat.push(got.map_or(Duration::from_secs(1), |_| t.elapsed()));
        std::thread::sleep(Duration::from_millis(20));
    }
    let sent = flood.join().unwrap();
    assert!(sent >= 95_000, "{sent} datagrams sent");
    lat.sort();
    let p99 = lat[(lat.len() * 99 / 100).min(lat.len() - 1)];
    let rss1 = rss_kb();
    eprintln!(
        "flood: {sent} datagrams from 10,000 ports; {} GCS commands, p50 {:?} p99 {:?} max {:?}; RSS {} -> {} kB",
        lat.len(),
        lat[lat.len() / 2],
        p99,
        lat[lat.len() - 1],
        rss0,
        rss1
    );
    assert!(p99 < Duration::from_millis(50), "p99 {p99:?}");
    assert!(
        rss1 < rss0 + 5 * 1024,
        "RSS grew {} kB",
        rss1.saturating_sub(rss0)
    );
    let st = h.status();
    assert!(st.stats.oversized > 1000, "{:?}", st.stats);
    assert!(st.stats.dropped_bytes > 1_000_000, "{:?}", st.stats);
    assert!(st.armed && st.in_air, "still flying");
    // The GCS is still a peer: it keeps getting the 1 Hz heartbeat.
    c.pump(Duration::from_millis(100));
    let since = Instant::now();
    c.pump(Duration::from_millis(2500));
    assert!(
        c.arrivals(since, |m| matches!(m, MavMessage::HEARTBEAT(_)))
            .len()
            >= 2
    );
    // Counted per peer and told.
    let told = c
        .texts()
        .into_iter()
        .any(|t| t.contains("malformed") && t.contains("oversized"));
    assert!(told, "{:?}", c.texts());
}
