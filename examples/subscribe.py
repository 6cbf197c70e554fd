#!/usr/bin/env python3
"""Reads tagsight's iceoryx2 services from Python and prints one JSON line per sample.

    pip install iceoryx2==0.10.0
    python3 examples/subscribe.py reads status [--prefix tagsight/] [--count N] [--timeout SECS]

The payload layouts below mirror src/publish/payload.rs field by field; docs/IPC.md is the
reference (offsets, sizes, units). The JSON lines have the same keys and values as
`tagsight subscribe SERVICE` prints. Only the iceoryx2 PyPI package and the standard library
are used. The script waits for the services to appear (it never creates one) and ends after
--count samples in total, after --timeout seconds (exit status 1 if --count was not reached),
or on SIGINT/SIGTERM.
"""

import argparse
import ctypes
import json
import sys
import time

import iceoryx2 as iox2

LAYOUT_VERSION = 2
EPC_CAPACITY = 62
MAX_TRAJECTORY_POINTS = 64
MAX_ANTENNAS = 8
MAX_TASKS = 16

u8, u16, u32, u64 = ctypes.c_uint8, ctypes.c_uint16, ctypes.c_uint32, ctypes.c_uint64
i64, f32, f64 = ctypes.c_int64, ctypes.c_float, ctypes.c_double


class Header(ctypes.Structure):
    _fields_ = [
        ("layout_version", u16),
        ("kind", u16),
        ("task", u16),
        ("reserved", u8 * 2),
        ("sequence", u64),
        ("utc_ns", i64),
    ]


class Epc(ctypes.Structure):
    _fields_ = [("len", u8), ("reserved", u8), ("bytes", u8 * EPC_CAPACITY)]


class Box(ctypes.Structure):
    _fields_ = [("x", f32), ("y", f32), ("w", f32), ("h", f32)]


class ReadPayload(ctypes.Structure):
    _fields_ = [
        ("header", Header),
        ("epc", Epc),
        ("present", u16),
        ("antenna", u16),
        ("channel_index", u16),
        ("tag_seen_count", u16),
        ("frequency_hz", u32),
        ("rospec_id", u32),
        ("phase_rad", f64),
        ("rssi_dbm", f64),
        ("doppler_hz", f64),
        ("first_seen_utc_us", u64),
    ]

    @staticmethod
    def type_name():
        return "TagsightReadV2"


class IdentityPayload(ctypes.Structure):
    _fields_ = [
        ("header", Header),
        ("epc", Epc),
        ("bbox", Box),
        ("in_roi", u8),
        ("reserved", u8 * 7),
        ("score", f64),
    ]

    @staticmethod
    def type_name():
        return "TagsightIdentityV2"


class TrajectoryPoint(ctypes.Structure):
    _fields_ = [("utc_ns", i64), ("position_m", f64 * 3), ("bbox", Box)]


class TrajectoryPayload(ctypes.Structure):
    _fields_ = [
        ("header", Header),
        ("epc", Epc),
        ("count", u32),
        ("dropped_points", u32),
        ("points", TrajectoryPoint * MAX_TRAJECTORY_POINTS),
    ]

    @staticmethod
    def type_name():
        return "TagsightTrajectoryV2"


class PositionPayload(ctypes.Structure):
    _fields_ = [
        ("header", Header),
        ("epc", Epc),
        ("position_m", f64 * 3),
        ("hdop", f64),
        ("scale", f64),
        ("array_index", u32),
        ("arrays", u32),
        ("family", u8),
        ("reserved", u8 * 7),
    ]

    @staticmethod
    def type_name():
        return "TagsightPositionV2"


class OrientationPayload(ctypes.Structure):
    _fields_ = [
        ("header", Header),
        ("epc_a", Epc),
        ("epc_b", Epc),
        ("azimuth_rad", f64),
        ("elevation_rad", f64),
        ("confidence", f64),
    ]

    @staticmethod
    def type_name():
        return "TagsightOrientationV2"


class RoiEventPayload(ctypes.Structure):
    _fields_ = [
        ("header", Header),
        ("epc", Epc),
        ("position_m", f64 * 3),
        ("confidence", f64),
        ("pass_", u32),
        ("decisions", u32),
        ("event", u8),
        ("reserved", u8 * 7),
    ]

    @staticmethod
    def type_name():
        return "TagsightRoiEventV2"


class TaskHealth(ctypes.Structure):
    _fields_ = [
        ("task", u16),
        ("kind", u8),
        ("state", u8),
        ("self_cal_state", u8),
        ("reserved", u8),
        ("self_cal_channels_ready", u16),
        ("samples", u64),
        ("lag_drops", u64),
        ("results", u64),
        ("restarts", u64),
        ("self_cal_channels", u16),
        ("reserved2", u8 * 2),
        ("self_cal_applied", u32),
        ("self_cal_samples", u64),
        ("self_cal_residual_rad", f64),
        ("self_cal_loaded_residual_rad", f64),
        ("vo_state", u8),
        ("reserved3", u8 * 3),
        ("vo_maps", u32),
        ("vo_tracked", u64),
        ("vo_lost", u64),
    ]


class StatusPayload(ctypes.Structure):
    _fields_ = [
        ("header", Header),
        ("uptime_ns", i64),
        ("clock_offset_ns", i64),
        ("frames_per_s", f64),
        ("reads_per_s", f64 * MAX_ANTENNAS),
        ("reads_dropped", u64),
        ("frames_dropped", u64),
        ("late_reads", u64),
        ("source_restarts", u64),
        ("antenna_count", u8),
        ("task_count", u8),
        ("flags", u8),
        ("reserved", u8 * 5),
        ("tasks", TaskHealth * MAX_TASKS),
    ]

    @staticmethod
    def type_name():
        return "TagsightStatusV3"


class DecodeError(Exception):
    """A payload this layout version cannot read (names the field)."""


def epc_hex(e, field):
    if e.len > EPC_CAPACITY:
        raise DecodeError(f"{field}.len is {e.len}, at most {EPC_CAPACITY}")
    return bytes(e.bytes[: e.len]).hex()


def box(b):
    return {"x": b.x, "y": b.y, "w": b.w, "h": b.h}


def read_fields(p):
    bits = ["antenna", "channel_index", "frequency_hz", "phase_rad", "rssi_dbm",
            "doppler_hz", "first_seen_utc_us", "rospec_id", "tag_seen_count"]
    if p.present >> len(bits):
        raise DecodeError(f"present is {p.present}, which this layout does not define")
    out = {"epc": epc_hex(p.epc, "epc")}
    for i, name in enumerate(bits):
        out[name] = getattr(p, name) if p.present & (1 << i) else None
    return out


def identity_fields(p):
    if p.in_roi not in (0, 1):
        raise DecodeError(f"in_roi is {p.in_roi}, which this layout does not define")
    return {"epc": epc_hex(p.epc, "epc"), "in_roi": p.in_roi == 1, "score": p.score,
            "bbox": box(p.bbox)}


def trajectory_fields(p):
    if p.count > MAX_TRAJECTORY_POINTS:
        raise DecodeError(f"count is {p.count}, at most {MAX_TRAJECTORY_POINTS}")
    points = [{"utc_ns": q.utc_ns, "position_m": list(q.position_m), "bbox": box(q.bbox)}
              for q in p.points[: p.count]]
    return {"epc": epc_hex(p.epc, "epc"), "dropped_points": p.dropped_points,
            "points": points}


def position_fields(p):
    if p.family > 2:
        raise DecodeError(f"family is {p.family}, which this layout does not define")
    return {"epc": epc_hex(p.epc, "epc"), "position_m": list(p.position_m), "hdop": p.hdop,
            "scale": p.scale, "array_index": p.array_index, "arrays": p.arrays,
            "family": ("determined", "mirror", "circle")[p.family]}


def orientation_fields(p):
    return {"epc_a": epc_hex(p.epc_a, "epc_a"), "epc_b": epc_hex(p.epc_b, "epc_b"),
            "azimuth_rad": p.azimuth_rad, "elevation_rad": p.elevation_rad,
            "confidence": p.confidence}


def roi_event_fields(p):
    if p.event not in (1, 2):
        raise DecodeError(f"event is {p.event}, which this layout does not define")
    return {"epc": epc_hex(p.epc, "epc"), "event": ("entered", "left")[p.event - 1],
            "pass": p.pass_, "position_m": list(p.position_m), "confidence": p.confidence,
            "decisions": p.decisions}


TASK_KINDS = ["unknown", "reads", "focus", "mvo", "orien3d"]
TASK_STATES = ["starting", "running", "waiting", "restarting", "stopped"]
SELF_CAL_STATES = ["off", "collecting", "converging", "converged", "drifting", "not_converging"]
VO_STATES = [None, "initialising", "tracking", "lost"]  # 0: no visual odometry


def status_fields(p):
    if p.antenna_count > MAX_ANTENNAS:
        raise DecodeError(f"antenna_count is {p.antenna_count}, at most {MAX_ANTENNAS}")
    if p.task_count > MAX_TASKS:
        raise DecodeError(f"task_count is {p.task_count}, at most {MAX_TASKS}")
    if p.flags >> 6:
        raise DecodeError(f"flags is {p.flags}, which this layout does not define")
    tasks = []
    for i, t in enumerate(p.tasks[: p.task_count]):
        if t.kind >= len(TASK_KINDS):
            raise DecodeError(f"tasks[{i}].kind is {t.kind}, which this layout does not define")
        if t.state >= len(TASK_STATES):
            raise DecodeError(f"tasks[{i}].state is {t.state}, which this layout does not define")
        if t.self_cal_state >= len(SELF_CAL_STATES):
            raise DecodeError(f"tasks[{i}].self_cal_state is {t.self_cal_state}, "
                              "which this layout does not define")
        self_cal = None
        if t.self_cal_state != 0:
            self_cal = {"state": SELF_CAL_STATES[t.self_cal_state],
                        "channels_ready": t.self_cal_channels_ready,
                        "channels": t.self_cal_channels, "samples": t.self_cal_samples,
                        "residual_rad": t.self_cal_residual_rad,
                        "loaded_residual_rad": t.self_cal_loaded_residual_rad,
                        "applied": t.self_cal_applied}
        if t.vo_state >= len(VO_STATES):
            raise DecodeError(f"tasks[{i}].vo_state is {t.vo_state}, "
                              "which this layout does not define")
        vo = None
        if t.vo_state != 0:
            vo = {"state": VO_STATES[t.vo_state], "maps": t.vo_maps, "tracked": t.vo_tracked,
                  "lost": t.vo_lost}
        tasks.append({"task": t.task, "kind": TASK_KINDS[t.kind], "state": TASK_STATES[t.state],
                      "samples": t.samples, "lag_drops": t.lag_drops, "results": t.results,
                      "restarts": t.restarts, "self_calibration": self_cal, "vo": vo})
    flag = lambda bit: bool(p.flags & (1 << bit))  # noqa: E731
    return {
        "uptime_ns": p.uptime_ns,
        "clock_offset_ns": p.clock_offset_ns if flag(2) else None,
        "frames_per_s": p.frames_per_s,
        "reads_per_s": list(p.reads_per_s[: p.antenna_count]),
        "reader_connected": flag(0),
        "camera_up": flag(1),
        "reads_dropped": p.reads_dropped,
        "frames_dropped": p.frames_dropped,
        "late_reads": p.late_reads,
        "source_restarts": p.source_restarts,
        "example_calibration": flag(5),
        "antennas_truncated": flag(3),
        "tasks_truncated": flag(4),
        "tasks": tasks,
    }


# service name -> (payload kind number, ctypes payload, field decoder)
SERVICES = {
    "reads": (1, ReadPayload, read_fields),
    "identities": (2, IdentityPayload, identity_fields),
    "trajectories": (3, TrajectoryPayload, trajectory_fields),
    "positions": (4, PositionPayload, position_fields),
    "orientations": (5, OrientationPayload, orientation_fields),
    "status": (6, StatusPayload, status_fields),
    "roi_events": (7, RoiEventPayload, roi_event_fields),
}


def decode(service, p):
    kind, _, fields = SERVICES[service]
    h = p.header
    if h.layout_version != LAYOUT_VERSION:
        raise DecodeError(f"header.layout_version is {h.layout_version}, "
                          f"this reader knows {LAYOUT_VERSION}")
    if h.kind != kind:
        raise DecodeError(f"header.kind is {h.kind}, the {service} service carries {kind}")
    out = {"service": service, "layout_version": h.layout_version, "sequence": h.sequence,
           "task": h.task, "utc_ns": h.utc_ns}
    out.update(fields(p))
    return out


def service_name(prefix, service):
    if prefix == "" or prefix.endswith("/"):
        return prefix + service
    return prefix + "/" + service


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("services", nargs="+", choices=sorted(SERVICES))
    ap.add_argument("--prefix", default="tagsight/")
    ap.add_argument("--count", type=int, help="end after this many samples (all services)")
    ap.add_argument("--timeout", type=float, help="end after this many seconds")
    args = ap.parse_args()

    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)  # IOX2_LOG_LEVEL=Warn: more
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    start = time.monotonic()

    def timed_out():
        return args.timeout is not None and time.monotonic() - start >= args.timeout

    # Keep each service object alive as long as its subscriber.
    subscribers = []
    try:
        for service in args.services:
            name = service_name(args.prefix, service)
            payload = SERVICES[service][1]
            while True:
                try:
                    port = (node.service_builder(iox2.ServiceName.new(name))
                            .publish_subscribe(payload).open())
                    break
                except iox2.PublishSubscribeOpenError as e:
                    if "DoesNotExist" not in repr(e) and "DoesNotExist" not in str(e):
                        raise
                    if timed_out():
                        print(f"subscribe.py: {name}: no such service within "
                              f"{args.timeout} s", file=sys.stderr)
                        return 1
                    node.wait(iox2.Duration.from_millis(100))
            subscribers.append((service, port, port.subscriber_builder().create()))
        print("subscribe.py: subscribed to "
              + ", ".join(service_name(args.prefix, s) for s, _, _ in subscribers),
              file=sys.stderr)

        received = 0
        while args.count is None or received < args.count:
            got = False
            for service, _, sub in subscribers:
                sample = sub.receive()
                if sample is None:
                    continue
                got = True
                try:
                    # allow_nan=False: NaN/inf are never published; one here is a bad sample.
                    line = json.dumps(decode(service, sample.payload().contents),
                                      allow_nan=False)
                except (DecodeError, ValueError) as e:
                    print(f"subscribe.py: {service}: skipped: {e}", file=sys.stderr)
                    continue
                finally:
                    del sample
                print(line, flush=True)
                received += 1
                if args.count is not None and received >= args.count:
                    break
            if got:
                continue
            if timed_out():
                if args.count is not None:
                    print(f"subscribe.py: {received} of {args.count} samples within "
                          f"{args.timeout} s", file=sys.stderr)
                    return 1
                return 0
            node.wait(iox2.Duration.from_millis(1))
    except iox2.NodeWaitFailure:
        pass  # SIGINT or SIGTERM
    except BrokenPipeError:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
