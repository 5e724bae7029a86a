"""A MAVLink 2 signing proxy for clients that cannot sign (issue 12).

MAVSDK has no message signing (mavlink/MAVSDK#1060, "not planned"; neither
MAVSDK-Python 4.x nor its C++ core exposes a key), so with `MAV_SIGN_CFG` 1
or 2 the daemon ignores everything a MAVSDK client commands. This proxy does
what a signing radio or a router with the key does on the client's side:

    MAVSDK  <-- udp -->  signing_proxy  <-- udp -->  quadsitl run --signing-key KEY

- client -> vehicle: every frame is decoded and packed again by pymavlink
  with the key (`MAVLink.signing`), keeping the client's system id,
  component id and sequence number; timestamps follow the wall clock and
  never go back. A frame pymavlink cannot decode (a message id its dialect
  does not know, a bad CRC) cannot be signed: it is dropped and counted.
- vehicle -> client: passed on untouched (the vehicle's frames are signed;
  MAVSDK parses signed frames without checking them).

Nothing else is checked, filtered or rewritten. Topology as the lossy proxy
(`quadsitl_gcs/lossy.py`): the daemon sends its link to `--vehicle-port`
(its `udpout` target, 14540 for the API link of instance 0); the proxy binds
that port and forwards to `--client-port`, where the client listens
(`udpin://0.0.0.0:PORT`), and sends the client's signed frames back to the
daemon from the vehicle-side socket.

    python sitl/signing_proxy.py --key $(cat key.hex) --vehicle-port 14540 --client-port 14541
    # then MAVSDK: await sdk.add_any_connection("udpin://0.0.0.0:14541")

`SigningProxy.captured` keeps the signed datagrams sent to the vehicle
(tests replay them: a replayed capture must be ignored).
"""

from __future__ import annotations

import argparse
import select
import socket
import sys
import threading
import time
from pathlib import Path

# The MAVLink 2 module itself: `mavutil.mavlink` is MAVLink 1 until a
# connection has seen a MAVLink 2 frame, and MAVLink 1 cannot be signed.
from pymavlink.dialects.v20 import all as mavlink

sys.path.insert(0, str(Path(__file__).resolve().parent))
from quadsitl_gcs.daemon import free_udp_port  # noqa: E402

# Signing timestamps: 10 µs units since 2015-01-01 00:00 UTC (mavlink.io
# "Message signing").
EPOCH_2015_UNIX_S = 1_420_070_400
UNITS_PER_S = 100_000


def signing_timestamp(unix_s: float | None = None) -> int:
    t = time.time() if unix_s is None else unix_s
    return int(max(t - EPOCH_2015_UNIX_S, 0.0) * UNITS_PER_S)


class SigningProxy:
    """Signs what the client sends; see the module docstring."""

    def __init__(self, key: bytes, vehicle_port: int, client_port: int | None = None,
                 link_id: int = 1, capture: bool = True, host: str = "127.0.0.1"):
        if len(key) != 32:
            raise ValueError(f"signing key: 32 bytes expected, got {len(key)}")
        self.client_port = client_port or free_udp_port()
        self.host = host
        # Decodes the client's frames (no key: it takes them as they come).
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        # Packs them again, signed.
        self._signer = mavlink.MAVLink(None)
        s = self._signer.signing
        s.secret_key, s.link_id, s.sign_outgoing = key, link_id, True
        s.timestamp = signing_timestamp()
        self.capture = capture
        self.captured: list[bytes] = []
        self.counts = {"to_vehicle": 0, "to_client": 0, "signed": 0, "unsignable": 0}
        self.vehicle_addr = None
        self.client_addr = (host, self.client_port)
        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_side.bind((host, vehicle_port))
        self.client_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.client_side.bind((host, 0))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="signing-proxy", daemon=True)
        self._thread.start()

    @property
    def mavsdk_url(self) -> str:
        return f"udpin://{self.host}:{self.client_port}"

    @property
    def pymavlink_url(self) -> str:
        return f"udpin:{self.host}:{self.client_port}"

    def sign(self, datagram: bytes) -> bytes:
        """Every frame of `datagram` signed with the key (undecodable ones dropped)."""
        out = bytearray()
        sg = self._signer
        for m in self._parser.parse_buffer(datagram) or []:
            if m.get_type() == "BAD_DATA":
                self.counts["unsignable"] += 1
                continue
            # The client's identity and sequence, not the proxy's.
            sg.seq, sg.srcSystem, sg.srcComponent = m.get_seq(), m.get_srcSystem(), m.get_srcComponent()
            # Strictly increasing (pymavlink adds 1 per frame) and never
            # behind the wall clock: a restarted proxy is never "old".
            sg.signing.timestamp = max(sg.signing.timestamp, signing_timestamp())
            out += m.pack(sg)
            self.counts["signed"] += 1
        return bytes(out)

    def _run(self) -> None:
        socks = [self.vehicle_side, self.client_side]
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select(socks, [], [], 0.05)
            except (OSError, ValueError):
                return
            for s in ready:
                try:
                    data, src = s.recvfrom(65536)
                except OSError:
                    continue
                if s is self.vehicle_side:
                    self.vehicle_addr = src
                    self.counts["to_client"] += 1
                    self.client_side.sendto(data, self.client_addr)
                    continue
                if self.vehicle_addr is None:
                    continue  # nowhere to send yet: the vehicle has not spoken
                signed = self.sign(data)
                if not signed:
                    continue
                if self.capture:
                    self.captured.append(signed)
                self.counts["to_vehicle"] += 1
                self.vehicle_side.sendto(signed, self.vehicle_addr)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1)
        self.vehicle_side.close()
        self.client_side.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--key", required=True, help="64 hex digits (the daemon's --signing-key)")
    ap.add_argument("--vehicle-port", type=int, default=14540,
                    help="port the daemon's link sends to (default 14540, the API link)")
    ap.add_argument("--client-port", type=int, default=14541,
                    help="port the client listens on (default 14541)")
    ap.add_argument("--link-id", type=int, default=1, help="signing link id (0-255)")
    a = ap.parse_args(argv)
    try:
        key = bytes.fromhex(a.key.strip())
    except ValueError:
        key = b""
    if len(key) != 32:
        ap.error("--key: 64 hex digits (32 bytes) expected")
    if not 0 <= a.link_id <= 255:
        ap.error("--link-id: 0-255")
    p = SigningProxy(key, a.vehicle_port, a.client_port, a.link_id, capture=False)
    print(f"signing proxy: vehicle side {p.host}:{a.vehicle_port}, client {p.mavsdk_url}", flush=True)
    try:
        while True:
            time.sleep(5)
            print(f"signing proxy: {p.counts}", flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        p.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
