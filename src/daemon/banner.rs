//! First contact: the one block `quadsitl run` prints on stdout once its
//! sockets are bound — who it is and how each kind of client connects to
//! each link — before the daemon goes quiet (events and problems go to
//! stderr through `tracing`).

use std::net::SocketAddr;
use std::path::Path;

use super::{Config, Speed};
use crate::link::{Identity, LinkMode, LinkUrl};

/// QGC's port: a `udpout` link to it needs nothing set up in QGC.
const QGC_PORT: u16 = 14550;

fn speed(s: Speed) -> String {
    match s {
        Speed::Factor(x) => format!("{x}x real time"),
        Speed::Max => "as fast as possible".into(),
    }
}

/// How clients reach one link, bound on `local`.
fn link_lines(url: &LinkUrl, local: SocketAddr) -> Vec<String> {
    let port = url.addr.port();
    let mut v = Vec::new();
    match url.mode {
        LinkMode::UdpOut => {
            v.push(format!(
                "link {url} (from local port {}): clients listen on port {port}",
                local.port()
            ));
            if port == QGC_PORT {
                v.push("  QGroundControl  just start it (it listens on UDP 14550)".into());
            }
            v.push(format!("  MAVSDK         udpin://0.0.0.0:{port}"));
            v.push(format!(
                "  pymavlink      udpin:0.0.0.0:{port} (or udpout:127.0.0.1:{} to share the link)",
                local.port()
            ));
        }
        LinkMode::UdpIn => {
            let host = if url.addr.ip().is_unspecified() {
                "127.0.0.1".to_string()
            } else {
                url.addr.ip().to_string()
            };
            let port = local.port();
            v.push(format!("link {url}: clients send to {host}:{port}"));
            v.push(format!("  MAVSDK         udpout://{host}:{port}"));
            v.push(format!("  pymavlink      udpout:{host}:{port}"));
        }
    }
    v
}

/// The block, without a trailing newline.
pub fn banner(
    cfg: &Config,
    ident: &Identity,
    links: &[(LinkUrl, SocketAddr)],
    log_dir: Option<&Path>,
) -> String {
    let mut v = vec![format!(
        "quadsitl {}: simulated PX4 quadrotor, system id {}, controller {}, {}, home {:.6},{:.6},{} m",
        env!("CARGO_PKG_VERSION"),
        ident.sysid,
        cfg.controller,
        speed(cfg.speed),
        cfg.home.lat_deg,
        cfg.home.lon_deg,
        cfg.home.alt_m
    )];
    for (u, local) in links {
        v.extend(link_lines(u, *local));
    }
    v.push(match log_dir {
        Some(d) => format!(
            "flight records in {}/ (.tlog, .csv, .ulg; QGC's Log Download fetches the .ulg)",
            d.display()
        ),
        None => "no flight records".into(),
    });
    v.push("Ctrl-C stops; from here on only events are printed (on stderr).".into());
    v.join("\n")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::{default_links, Autopilot};

    #[test]
    fn tells_each_client_how_to_connect() {
        let cfg = Config::new(
            crate::params::Params::default(),
            crate::control::ControllerKind::DEFAULT,
        );
        let ident = Identity::new(1, Autopilot::Px4);
        let links: Vec<_> = default_links(0)
            .unwrap()
            .into_iter()
            .map(|u| (u, u.local.unwrap()))
            .collect();
        let b = banner(&cfg, &ident, &links, Some(Path::new("logs")));
        assert!(b.starts_with("quadsitl "));
        assert!(b.contains("system id 1"));
        assert!(b.contains("home 47.397742,8.545594,488 m"));
        assert!(b.contains("QGroundControl  just start it"));
        assert!(b.contains("udpin://0.0.0.0:14540"));
        assert!(b.contains("udpin:0.0.0.0:14550"));
        assert!(b.contains("udpout:127.0.0.1:18570"));
        assert!(b.contains("udpout:127.0.0.1:14580"));
        assert!(b.contains("logs/"));
        assert!(b.lines().count() <= 12, "one short block:\n{b}");
        let u: LinkUrl = "udpin:0.0.0.0:14560".parse().unwrap();
        let b = banner(&cfg, &ident, &[(u, u.addr)], None);
        assert!(b.contains("udpout://127.0.0.1:14560"));
        assert!(!b.contains("QGroundControl"));
        assert!(b.contains("no flight records"));
    }
}
