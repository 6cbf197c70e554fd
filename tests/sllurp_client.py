#!/usr/bin/env python3
"""Drives sllurp's own LLRP client (sllurp 3.0.5, PyPI) against a reader, for tests/sllurp.rs.

    python3 tests/sllurp_client.py HOST PORT [--seconds S]

sllurp's LLRPReaderClient runs with its default LLRPReaderConfig (reset_on_connect on, so it
sends DELETE_ACCESSSPEC and DELETE_ROSPEC of all specs while connecting; keepalive 60 s;
antenna 1; report content as sllurp chooses) except for one setting: the Impinj tag report
content selector (RF phase angle, peak RSSI, Doppler), without which no reader reports phase.
It inventories for S seconds, then disconnects the way sllurp does (client.disconnect():
DELETE_ACCESSSPEC, DELETE_ROSPEC, then the socket is closed) and waits for that to finish.

Prints one JSON line on stdout:
  reads               tag reports received
  reads_with_phase    of those, how many carry ImpinjRFPhaseAngle (sllurp's name)
  reads_with_rssi     how many carry ImpinjPeakRSSI
  reads_with_doppler  how many carry ImpinjRFDopplerFrequency
  epcs                distinct EPCs (hex, lower case)
  states              the sllurp client states it went through, by name, in order
  disconnected        whether sllurp's disconnect completed (its thread ended within 60 s:
                      on a loaded machine its own decode of the reports queued ahead of the
                      responses is slow)
  errors              sllurp log records at ERROR level or above ("level: message")
Exits 0 whatever it measured (the test judges), 2 when sllurp cannot be imported.
"""
import argparse
import json
import logging
import sys
import threading
import time

try:
    from sllurp.llrp import LLRPReaderClient, LLRPReaderConfig, LLRPReaderState
except ImportError as e:  # the Rust test checks for this before running the script
    print(f"cannot import sllurp: {e}", file=sys.stderr)
    sys.exit(2)


class Collect(logging.Handler):
    """Keeps every sllurp log record at ERROR or above."""

    def __init__(self):
        super().__init__(level=logging.ERROR)
        self.records = []

    def emit(self, record):
        self.records.append(f"{record.levelname}: {record.getMessage()}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("host")
    ap.add_argument("port", type=int)
    ap.add_argument("--seconds", type=float, default=2.0)
    args = ap.parse_args()

    errors = Collect()
    sllurp_log = logging.getLogger("sllurp")
    sllurp_log.addHandler(errors)
    sllurp_log.setLevel(logging.INFO)

    config = LLRPReaderConfig(
        {
            "impinj_tag_content_selector": {
                "EnableRFPhaseAngle": True,
                "EnablePeakRSSI": True,
                "EnableRFDopplerFrequency": True,
            }
        }
    )
    client = LLRPReaderClient(args.host, args.port, config)

    lock = threading.Lock()
    reads = []
    states = []
    inventorying = threading.Event()

    def on_tags(_reader, tags):
        with lock:
            reads.extend(tags)

    def on_state(_reader, state):
        states.append(LLRPReaderState.getStateName(state))
        if state == LLRPReaderState.STATE_INVENTORYING:
            inventorying.set()

    client.add_tag_report_callback(on_tags)
    for _name, st in LLRPReaderState.getStates():
        client.add_state_callback(st, on_state)

    client.connect()
    # Inventory for the given time once sllurp says it is inventorying (at most 10 s to get
    # there), then stop the way sllurp's own tools do.
    if inventorying.wait(10):
        time.sleep(args.seconds)
    client.disconnect()
    client.join(60)
    disconnected = not client.is_alive()
    if not disconnected:
        client.hard_disconnect()

    with lock:
        got = list(reads)
    epcs = set()
    with_phase = with_rssi = with_doppler = 0
    for t in got:
        epc = t.get("EPC-96", t.get("EPC"))
        if isinstance(epc, bytes):
            epc = epc.decode("ascii", "replace")
        if epc is not None:
            epcs.add(str(epc).lower())
        with_phase += "ImpinjRFPhaseAngle" in t
        with_rssi += "ImpinjPeakRSSI" in t
        with_doppler += "ImpinjRFDopplerFrequency" in t
    print(
        json.dumps(
            {
                "reads": len(got),
                "reads_with_phase": with_phase,
                "reads_with_rssi": with_rssi,
                "reads_with_doppler": with_doppler,
                "epcs": sorted(epcs),
                "states": states,
                "disconnected": disconnected,
                "errors": errors.records,
            }
        )
    )


if __name__ == "__main__":
    main()
