"""``log.mcap``: one throw as an MCAP file that Foxglove and PlotJuggler open without setup.

Written after the flight from the run's outputs (``ThrowResult.log`` at IMU rate, the raw
streams of a ``sim.Recording``, the events): the stack never sees any of it. Poses, transforms,
images and log lines use Foxglove's well-known schemas (protobuf, the SDK's message classes);
the raw IMU and range samples and the flat telemetry, for which Foxglove has no schema, are
JSON with the JSON Schemas below (units in their descriptions). Every message's log time and
``timestamp`` is the simulated time in ns (``sim.time_ns``). The topics and their units are
listed in docs/OUTPUTS.md.

Writer: the Foxglove SDK (``foxglove-sdk``, a Rust MCAP writer), chosen by measurement on a
default throw (docs/OUTPUTS.md): the same size as the ``mcap`` package's Python writer with
``foxglove-schemas-protobuf``, and with ``orjson`` for the JSON 1.1 s against 5.7 s; ``mcap``
reads the file back (tests, ``quadrecover export euroc``).
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

TOPICS = {  # topic -> what it carries (docs/OUTPUTS.md has fields and units)
    "/imu": "raw IMU samples as the stack received them (JSON quadrecover.ImuSample)",
    "/range": "raw range samples as the stack received them (JSON quadrecover.RangeSample)",
    "/camera/image/compressed": "camera frames, every n-th (foxglove.CompressedImage)",
    "/camera/calibration": "the rendering camera's intrinsics, one per frame (foxglove.CameraCalibration)",
    "/tf": "true pose of the body in the world (foxglove.FrameTransforms)",
    "/tf_static": "true mounts body->imu, body->camera, body->range (foxglove.FrameTransforms)",
    "/truth/pose": "true pose of the body (foxglove.PoseInFrame, world)",
    "/truth/odometry": "true pose and twist, velocities in body axes (foxglove.Odometry)",
    "/truth/state": "true world velocity, Euler angles, rotor thrusts, phase, contact (JSON)",
    "/truth/imu_bias": "the IMU's true biases at each sample (JSON)",
    "/estimate/imu_attitude": "IMU attitude estimator (22)-(26), orientation only (foxglove.PoseInFrame)",
    "/estimate/height": "height filter (27)-(28) (JSON)",
    "/estimate/vision_pose": "EKF / vision pose where present, in the EKF's own frame (foxglove.PoseInFrame, vision)",
    "/reference": "position, height and heading references (JSON)",
    "/command": "desired acceleration, thrust, body rates, torque, rotor thrusts (JSON)",
    "/stack/telemetry": "every telemetry key of OnboardStack.telemetry, flat (JSON)",
    "/events": "release, stage transitions, the stack's events, the outcome (foxglove.Log)",
}


def _vec3(desc: str) -> dict:
    return {
        "type": "object",
        "description": desc,
        "properties": {k: {"type": ["number", "null"]} for k in ("x", "y", "z")},
    }


_NUM = {"type": ["number", "null"]}  # null where the value is not defined (NaN)

SCHEMAS = {  # JSON Schemas of the JSON channels
    "quadrecover.ImuSample": {
        "type": "object",
        "description": "one IMU sample as the stack received it (sensor axes)",
        "properties": {
            "frame_id": {"type": "string"},
            "angular_velocity": _vec3("rad/s, measured body rates"),
            "linear_acceleration": _vec3("m/s^2, measured specific force (level at rest: z = +9.81)"),
        },
    },
    "quadrecover.RangeSample": {
        "type": "object",
        "description": "one range sample as the stack received it",
        "properties": {
            "frame_id": {"type": "string"},
            "distance": {**_NUM, "description": "m along body -z; null: no reading"},
            "valid": {"type": "boolean"},
        },
    },
    "quadrecover.TruthState": {
        "type": "object",
        "description": "the world's truth at an IMU sample",
        "properties": {
            "velocity_W": _vec3("m/s, centre-of-mass velocity in the world frame"),
            "roll": {**_NUM, "description": "rad, ZYX Euler angles of q_WB"},
            "pitch": {**_NUM, "description": "rad"},
            "yaw": {**_NUM, "description": "rad"},
            "thrust": {"type": "array", "items": _NUM, "description": "N, actual rotor thrusts f1..f4"},
            "phase": {"type": "integer", "description": "0 held, 1 push, 2 free"},
            "contact": {"type": "integer", "description": "1 while touching the ground"},
        },
    },
    "quadrecover.ImuBias": {
        "type": "object",
        "description": "the IMU's true biases (world's truth, sensor axes)",
        "properties": {"gyro": _vec3("rad/s"), "acc": _vec3("m/s^2")},
    },
    "quadrecover.Height": {
        "type": "object",
        "description": "height filter (27)-(28)",
        "properties": {
            "z": {**_NUM, "description": "m, height above the ground"},
            "z_dot": {**_NUM, "description": "m/s"},
        },
    },
    "quadrecover.Reference": {
        "type": "object",
        "description": "the stack's references (EKF frame)",
        "properties": {
            "p_ref": _vec3("m, position reference (stage 5)"),
            "z_ref": {**_NUM, "description": "m, height reference (stages 3-4)"},
            "psi_ref": {**_NUM, "description": "rad, heading reference"},
        },
    },
    "quadrecover.Command": {
        "type": "object",
        "description": "the stack's commands",
        "properties": {
            "a_des": _vec3("m/s^2, desired acceleration (8)-(9)"),
            "c_des": {**_NUM, "description": "m/s^2, desired mass-normalised collective thrust"},
            "omega_des": _vec3("rad/s, desired body rates"),
            "tau": _vec3("N m, body torque (21)"),
            "thrust": {"type": "array", "items": _NUM, "description": "N, commanded rotor thrusts f1..f4"},
        },
    },
    "quadrecover.Telemetry": {
        "type": "object",
        "description": "OnboardStack.telemetry() flat, SI units (its docstring and docs/OUTPUTS.md); null for NaN",
    },
}


def _dumps(obj: dict) -> bytes:
    import orjson

    return orjson.dumps(obj)


def _xyz(x: float, y: float, z: float) -> dict:
    return {"x": x, "y": y, "z": z}  # orjson writes NaN as null


def _quat_from_matrix(R: np.ndarray) -> tuple[float, float, float, float]:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return float(w), float(x), float(y), float(z)


class _Out:
    """The Foxglove SDK's MCAP writer with one channel per topic (counted): Foxglove's schemas
    through the SDK's own message classes, JSON as bytes from orjson (NaN written as null)."""

    def __init__(self, path: Path):
        import foxglove

        self.fg = foxglove
        self.ctx = foxglove.Context()
        # one compression thread: a campaign's throws already fill the cores
        opts = foxglove.mcap.MCAPWriteOptions(compression_threads=0)
        self.writer = foxglove.open_mcap(path, allow_overwrite=True, context=self.ctx, writer_options=opts)
        self.channels: dict[str, object] = {}
        self.counts: dict[str, int] = {}

    def foxglove(self, topic: str, channel_cls) -> None:
        self.channels[topic] = channel_cls(topic, context=self.ctx)
        self.counts[topic] = 0

    def json(self, topic: str, schema: str) -> None:
        import orjson

        fg = self.fg
        sch = fg.Schema(name=schema, encoding="jsonschema", data=orjson.dumps(SCHEMAS[schema]))
        self.channels[topic] = fg.Channel(topic, message_encoding="json", schema=sch, context=self.ctx)
        self.counts[topic] = 0

    def write(self, topic: str, t_ns: int, msg) -> None:
        """``msg`` a Foxglove message, or a dict for a JSON topic."""
        self.channels[topic].log(_dumps(msg) if type(msg) is dict else msg, log_time=t_ns)
        self.counts[topic] += 1

    def close(self, metadata: dict[str, str] | None) -> None:
        if metadata:
            self.writer.write_metadata("quadrecover", {k: str(v) for k, v in metadata.items()})
        self.writer.close()


def write_mcap(path: Path, result, recording, spec, metadata: dict[str, str] | None = None) -> dict[str, int]:
    """Write ``path`` from a recorded throw: ``result`` a ``sim.ThrowResult`` with its log
    (``run_throw(record=True)``), ``recording`` the ``sim.Recording`` of the same run, ``spec``
    the ``world.spec.WorldSpec`` it flew in (true mounts and camera). ``metadata`` goes into an
    MCAP metadata record "quadrecover". Returns the message count per topic."""
    from foxglove import channels as fc
    from foxglove.messages import (
        CameraCalibration,
        CompressedImage,
        FrameTransform,
        FrameTransforms,
        Log,
        LogLevel,
        Odometry,
        Pose,
        PoseInFrame,
        Quaternion,
        Timestamp,
        Vector3,
    )
    from scipy.spatial.transform import Rotation

    from ..sim import Outcome, time_ns

    log = result.log
    if log is None:
        raise ValueError("write_mcap needs a recorded throw (run_throw(record=True))")

    def stamp(t_ns: int) -> Timestamp:
        return Timestamp(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)

    out = _Out(path)
    try:
        for topic, cls in (
            ("/tf", fc.FrameTransformsChannel),
            ("/tf_static", fc.FrameTransformsChannel),
            ("/truth/pose", fc.PoseInFrameChannel),
            ("/truth/odometry", fc.OdometryChannel),
            ("/estimate/imu_attitude", fc.PoseInFrameChannel),
            ("/estimate/vision_pose", fc.PoseInFrameChannel),
            ("/events", fc.LogChannel),
        ):
            out.foxglove(topic, cls)
        if recording.frame_every:
            out.foxglove("/camera/image/compressed", fc.CompressedImageChannel)
            out.foxglove("/camera/calibration", fc.CameraCalibrationChannel)
        for topic, schema in (
            ("/imu", "quadrecover.ImuSample"),
            ("/range", "quadrecover.RangeSample"),
            ("/truth/state", "quadrecover.TruthState"),
            ("/truth/imu_bias", "quadrecover.ImuBias"),
            ("/estimate/height", "quadrecover.Height"),
            ("/reference", "quadrecover.Reference"),
            ("/command", "quadrecover.Command"),
            ("/stack/telemetry", "quadrecover.Telemetry"),
        ):
            out.json(topic, schema)

        t = log["t"].to_numpy()
        ns = [time_ns(x) for x in t.tolist()]
        t0 = min(ns[0], time_ns(recording.imu[0][0])) if recording.imu else ns[0]

        # the true mounts (world's truth), R_B<child> as in world/imu.py, camera.py, rangefinder.py
        tilt = spec.rangefinder.mount_tilt
        mounts = [
            ("imu", spec.imu.lever_arm_B, Rotation.from_rotvec(spec.imu.misalignment).as_matrix()),
            ("camera", spec.camera.t_BC, spec.camera.R_BC),
            ("range", spec.rangefinder.offset_B, Rotation.from_rotvec([tilt[0], tilt[1], 0.0]).as_matrix()),
        ]
        static = [
            FrameTransform(
                timestamp=stamp(t0),
                parent_frame_id="body",
                child_frame_id=child,
                translation=Vector3(x=float(r[0]), y=float(r[1]), z=float(r[2])),
                rotation=Quaternion(**dict(zip("wxyz", _quat_from_matrix(np.asarray(R))))),
            )
            for child, r, R in mounts
        ]
        out.write("/tf_static", t0, FrameTransforms(transforms=static))

        col = {c: log[c].to_numpy().tolist() for c in ("x", "y", "z", "qw", "qx", "qy", "qz", "p", "q", "r")}
        col.update({c: log[c].to_numpy().tolist() for c in ("vx", "vy", "vz", "roll", "pitch", "yaw")})
        col.update({c: log[c].to_numpy().tolist() for c in ("f1", "f2", "f3", "f4", "phase", "contact")})
        est_keys = [k for k in log.columns if k.startswith("est_")]
        names = [k[4:] for k in est_keys]
        est = log[est_keys].to_numpy().tolist() if est_keys else None
        # body-axes velocity for Odometry (its linear velocity is in the body frame)
        q_xyzw = log[["qx", "qy", "qz", "qw"]].to_numpy()
        v_W = np.array(log[["vx", "vy", "vz"]].to_numpy(), dtype=float)  # a writable copy for scipy
        v_B = Rotation.from_quat(q_xyzw).apply(v_W, inverse=True).tolist()
        for i, tn in enumerate(ns):
            ts = stamp(tn)
            p = (col["x"][i], col["y"][i], col["z"][i])
            q = (col["qw"][i], col["qx"][i], col["qy"][i], col["qz"][i])
            pos, ori = Vector3(x=p[0], y=p[1], z=p[2]), Quaternion(w=q[0], x=q[1], y=q[2], z=q[3])
            body = Pose(position=pos, orientation=ori)
            out.write(
                "/tf",
                tn,
                FrameTransforms(
                    transforms=[
                        FrameTransform(
                            timestamp=ts,
                            parent_frame_id="world",
                            child_frame_id="body",
                            translation=pos,
                            rotation=ori,
                        )
                    ]
                ),
            )
            out.write("/truth/pose", tn, PoseInFrame(timestamp=ts, frame_id="world", pose=body))
            vb = v_B[i]
            odo = Odometry(
                timestamp=ts,
                frame_id="world",
                body_frame_id="body",
                pose=body,
                linear_velocity=Vector3(x=vb[0], y=vb[1], z=vb[2]),
                angular_velocity=Vector3(x=col["p"][i], y=col["q"][i], z=col["r"][i]),
            )
            out.write("/truth/odometry", tn, odo)
            out.write(
                "/truth/state",
                tn,
                {
                    "velocity_W": _xyz(col["vx"][i], col["vy"][i], col["vz"][i]),
                    "roll": col["roll"][i],
                    "pitch": col["pitch"][i],
                    "yaw": col["yaw"][i],
                    "thrust": [col["f1"][i], col["f2"][i], col["f3"][i], col["f4"][i]],
                    "phase": int(col["phase"][i]),
                    "contact": int(col["contact"][i]),
                },
            )
            if est is None:
                continue
            # a stack without some telemetry (the ArduPilot baseline has no position reference) writes NaN
            e = defaultdict(lambda: math.nan, zip(names, est[i]))
            q_imu = (e["q_imu_w"], e["q_imu_x"], e["q_imu_y"], e["q_imu_z"])
            att = PoseInFrame(timestamp=ts, frame_id="world", pose=_pose((0.0, 0.0, 0.0), q_imu))
            out.write("/estimate/imu_attitude", tn, att)
            out.write("/estimate/height", tn, {"z": e["z_hat"], "z_dot": e["zdot_hat"]})
            vp = (e.get("vis_p_x", math.nan), e.get("vis_p_y", math.nan), e.get("vis_p_z", math.nan))
            if all(math.isfinite(v) for v in vp):  # vision ready and used (stages 3-5)
                q_hat = (e["q_w"], e["q_x"], e["q_y"], e["q_z"])
                vis = PoseInFrame(timestamp=ts, frame_id="vision", pose=_pose(vp, q_hat))
                out.write("/estimate/vision_pose", tn, vis)
            out.write(
                "/reference",
                tn,
                {
                    "p_ref": _xyz(e["p_ref_x"], e["p_ref_y"], e["p_ref_z"]),
                    "z_ref": e["z_ref"],
                    "psi_ref": e["psi_ref"],
                },
            )
            out.write(
                "/command",
                tn,
                {
                    "a_des": _xyz(e["a_des_x"], e["a_des_y"], e["a_des_z"]),
                    "c_des": e["c_des"],
                    "omega_des": _xyz(e["omega_des_x"], e["omega_des_y"], e["omega_des_z"]),
                    "tau": _xyz(e["tau_x"], e["tau_y"], e["tau_z"]),
                    "thrust": [e["f1"], e["f2"], e["f3"], e["f4"]],
                },
            )
            out.write("/stack/telemetry", tn, e)

        for row in recording.imu:
            tn = time_ns(row[0])
            imu = {
                "frame_id": "imu",
                "angular_velocity": _xyz(*row[1:4]),
                "linear_acceleration": _xyz(*row[4:7]),
            }
            out.write("/imu", tn, imu)
            out.write("/truth/imu_bias", tn, {"gyro": _xyz(*row[7:10]), "acc": _xyz(*row[10:13])})
        for tr, d in recording.range:
            out.write("/range", time_ns(tr), {"frame_id": "range", "distance": d, "valid": d == d})
        cam = spec.camera.image()  # the delivered (binned) frames' size and intrinsics
        for tf_, data in recording.frames:
            tn = time_ns(tf_)
            ts = stamp(tn)
            img = CompressedImage(timestamp=ts, frame_id="camera", data=data, format=recording.frame_format)
            out.write("/camera/image/compressed", tn, img)
            cal = CameraCalibration(
                timestamp=ts,
                frame_id="camera",
                width=cam.width,
                height=cam.height,
                distortion_model="plumb_bob",  # k1 k2 p1 p2 k3: the world's radial model, no tangential
                D=[cam.k1, cam.k2, 0.0, 0.0, 0.0],
                K=[cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0],
                R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                P=[cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            )
            out.write("/camera/calibration", tn, cal)

        events = [(result.t_release, "release", "", LogLevel.Info)]
        events += [(te, name, detail, LogLevel.Info) for te, name, detail in result.events]
        level = LogLevel.Info if result.outcome is Outcome.RECOVERED else LogLevel.Warning
        outcome = f"{result.outcome.value} {result.failure_class}".strip()
        events.append((float(t[-1]), "outcome", outcome, level))
        for te, name, detail, lvl in sorted(events, key=lambda e: e[0]):
            tn = time_ns(te)
            text = f"{name}: {detail}" if detail else name
            out.write("/events", tn, Log(timestamp=stamp(tn), level=lvl, message=text, name="quadrecover"))
    finally:
        out.close(metadata)
    return out.counts


def _pose(p, q):
    from foxglove.messages import Pose, Quaternion, Vector3

    return Pose(
        position=Vector3(x=p[0], y=p[1], z=p[2]), orientation=Quaternion(w=q[0], x=q[1], y=q[2], z=q[3])
    )


def read_topic(path: Path, topic: str) -> list[tuple[int, object]]:
    """(log time in ns, decoded message) of every message on ``topic`` of an MCAP file: JSON as
    dicts, protobuf as messages."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), _json_decoder_factory()])
        return [(m.log_time, d) for _, _, m, d in reader.iter_decoded_messages(topics=[topic])]


def _json_decoder_factory():
    from mcap.decoder import DecoderFactory

    class JsonDecoder(DecoderFactory):
        def decoder_for(self, message_encoding, schema):
            return json.loads if message_encoding == "json" else None

    return JsonDecoder()
