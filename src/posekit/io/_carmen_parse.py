"""Parsing of CARMEN message lines into laser-log records (used by :mod:`posekit.io.carmen`).

Lines of one chunk are grouped by message type and each group's numbers are converted in
one numpy call; the records come back in file order.  Not a format module (the leading
underscore keeps the format registry from loading it).
"""

from __future__ import annotations

import functools
import math
from collections import Counter
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from posekit.errors import FormatError
from posekit.io.textlines import TokenBatch
from posekit.types.laserlog import OdometryRecord, ParamRecord, Record, ScanRecord
from posekit.types.scan import LaserScan, rep117_from_raw

__all__ = ["EXTRA_KEYS", "FLASER_NO_RETURN_M", "FLASER_WRITE_NO_RETURN_M", "CarmenParser",
           "flaser_beam_geometry"]

#: FLASER readings at or above this (m) mean "no return" (SICK codes 81.83-81.91 m).
FLASER_NO_RETURN_M = 81.0
#: Value written for ``+inf`` in FLASER lines: the SICK "no return" code CARMEN tools expect.
FLASER_WRITE_NO_RETURN_M = 81.91

_POSE_FIELDS = ("x", "y", "theta", "odom_x", "odom_y", "odom_theta")
_ODOM_FIELDS = ("x", "y", "theta", "tv", "rv", "accel", "ipc_ts", "logger_ts")
_RL_HEAD = ("laser_type", "start_angle", "fov", "angular_res", "max_range", "accuracy", "remission_mode")
_RL_TAIL = ("laser_x", "laser_y", "laser_theta", "robot_x", "robot_y", "robot_theta", "tv", "rv",
            "forward_safety_dist", "side_safety_dist", "turn_axis")
#: ROBOTLASER1 values kept in ``ScanRecord.extra`` (with ``fov``).
EXTRA_KEYS = ("laser_type", "accuracy", "remission_mode", "tv", "rv", "forward_safety_dist",
              "side_safety_dist", "turn_axis")


def _flaser_field(k: int, n: int) -> str:
    """Error-message name of token ``k`` after the beam count of a FLASER line with ``n`` ranges."""
    return f"range {k + 1} of {n}" if k < n else (_POSE_FIELDS + ("ipc_ts", "logger_ts"))[k - n]


def flaser_beam_geometry(n: int) -> tuple[float, float]:
    """``(angle_min, angle_increment)`` (rad) CARMEN assumes for an ``n``-beam FLASER scan."""
    for base, step_deg in ((180, 1.0), (360, 0.5), (720, 0.25)):
        if n in (base, base + 1):
            return -math.pi / 2, math.radians(step_deg)
    return -math.pi / 2, (math.pi / (n - 1) if n > 1 else 0.0)


class CarmenParser:
    """Turns the lines of a chunk into records (numbers converted in bulk per message type)."""

    def __init__(self, path: Path, no_return: float, angle_min: float | None,
                 angle_increment: float | None, skipped: Counter[str]) -> None:
        self.path = path
        self.no_return = no_return
        self.angle_min = angle_min
        self.angle_increment = angle_increment
        self.skipped = skipped

    # -- dispatch -------------------------------------------------------------------------
    def records(self, numbered: Iterable[tuple[int, bytes]]) -> list[tuple[int, Record]]:
        flaser: list[tuple[int, list[bytes]]] = []
        odom: list[tuple[int, list[bytes]]] = []
        robotlaser: list[tuple[int, list[bytes]]] = []
        param: list[tuple[int, list[bytes]]] = []
        for line_no, line in numbered:
            tokens = line.split()
            if not tokens or tokens[0].startswith(b"#"):
                continue
            kind = tokens[0]
            if kind == b"FLASER":
                flaser.append((line_no, tokens))
            elif kind == b"ODOM":
                odom.append((line_no, tokens))
            elif kind == b"ROBOTLASER1":
                robotlaser.append((line_no, tokens))
            elif kind == b"PARAM":
                param.append((line_no, tokens))
            else:
                self.skipped[kind.decode("utf-8", "replace")] += 1
        out: list[tuple[int, Record]] = []
        errors: list[FormatError] = []
        for rows, parse in ((flaser, self._flaser), (odom, self._odom), (robotlaser, self._robotlaser),
                            (param, self._params)):
            if rows:
                try:
                    out.extend(parse(rows))
                except FormatError as exc:
                    errors.append(exc)
        if errors:  # report the first bad line of the chunk, whatever its message type
            raise min(errors, key=lambda e: e.line or 0)
        out.sort(key=lambda item: item[0])
        return out

    def _fail(self, line: int, message: str) -> FormatError:
        return FormatError(self.path, message, line=line)

    def _int(self, token: bytes, line: int, what: str) -> int:
        try:
            value = int(token)
        except ValueError:
            raise self._fail(line, f"expected an integer beam count for {what}, got "
                                   f"{token.decode('utf-8', 'replace')!r}") from None
        if value < 0:
            raise self._fail(line, f"expected a non-negative beam count for {what}, got {value}")
        return value

    def _check_finite(self, values: np.ndarray, lines: list[int], what: str, names: tuple[str, ...]) -> None:
        bad = ~np.isfinite(values)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise self._fail(lines[row], f"{what}: {names[col]} is {values[row, col]} "
                                         "(expected a finite number)")

    # -- messages -------------------------------------------------------------------------
    def _params(self, rows: list[tuple[int, list[bytes]]]) -> list[tuple[int, Record]]:
        return [(line, self._param(line, tokens)) for line, tokens in rows]

    def _param(self, line: int, tokens: list[bytes]) -> ParamRecord:
        if len(tokens) < 3:
            raise self._fail(line, f"PARAM needs a name and a value, got {len(tokens) - 1} field(s)")
        text = [t.decode("utf-8", "replace") for t in tokens]

        def number(token: str) -> float | None:
            try:
                return float(token)
            except ValueError:
                return None

        logger_ts = number(text[-1]) if len(text) >= 5 else None
        ipc_ts = number(text[-3]) if len(text) >= 6 else None
        if ipc_ts is not None and logger_ts is not None:
            return ParamRecord(name=text[1], value=" ".join(text[2:-3]), ipc_ts=ipc_ts, host=text[-2],
                               logger_ts=logger_ts)
        if logger_ts is not None:  # old form: no ipc_ts
            return ParamRecord(name=text[1], value=" ".join(text[2:-2]), ipc_ts=math.nan, host=text[-2],
                               logger_ts=logger_ts)
        return ParamRecord(name=text[1], value=" ".join(text[2:]))

    def _odom(self, rows: list[tuple[int, list[bytes]]]) -> list[tuple[int, Record]]:
        batch = TokenBatch(self.path)
        for line, tokens in rows:
            if len(tokens) != 10:
                raise self._fail(line, "ODOM needs 9 fields (x y theta tv rv accel ipc_ts host logger_ts), "
                                       f"got {len(tokens) - 1}")
            batch.add(line, tokens[1:8] + tokens[9:10], label="ODOM", fields=_ODOM_FIELDS)
        values = batch.floats().reshape(-1, 8)
        lines = batch.line_numbers
        self._check_finite(values[:, [0, 1, 2, 6]], lines, "ODOM", ("x", "y", "theta", "ipc_ts"))
        poses = np.array(values[:, :3], order="C")
        poses.flags.writeable = False  # shared, read-only, by the records
        out: list[tuple[int, Record]] = []
        for (line, tokens), v, pose in zip(rows, values.tolist(), poses):
            out.append((line, OdometryRecord(pose, v[6], v[3], v[4], v[5],
                                              tokens[8].decode("utf-8", "replace"), v[7])))
        return out

    def _flaser(self, rows: list[tuple[int, list[bytes]]]) -> list[tuple[int, Record]]:
        batch = TokenBatch(self.path)
        counts = []
        for line, tokens in rows:
            if len(tokens) < 2:
                raise self._fail(line, "FLASER needs a beam count n, then n ranges, 6 pose values, "
                                       "ipc_ts host logger_ts; the line ends after 'FLASER'")
            n = self._int(tokens[1], line, "FLASER")
            if len(tokens) != n + 11:
                raise self._fail(line, f"FLASER with n = {n} needs {n} ranges + 6 pose values + "
                                       f"ipc_ts host logger_ts = {n + 9} fields after n, got {len(tokens) - 2}")
            batch.add(line, tokens[2:n + 9] + tokens[n + 10:n + 11], label="FLASER",
                      fields=functools.partial(_flaser_field, n=n))
            counts.append(n)
        values = batch.floats()
        lines = batch.line_numbers
        out: list[tuple[int, Record]] = []
        groups: dict[int, list[int]] = {}
        for i, n in enumerate(counts):
            groups.setdefault(n, []).append(i)
        if len(groups) == 1:
            n = counts[0]
            blocks = {n: (list(range(len(counts))), values.reshape(len(counts), n + 8))}
        else:
            starts = np.concatenate(([0], np.cumsum(np.asarray(counts) + 8)))
            blocks = {n: (idx, np.stack([values[starts[i]:starts[i + 1]] for i in idx]))
                      for n, idx in groups.items()}
        for n, (idx, block) in blocks.items():
            block_lines = [lines[i] for i in idx]
            self._check_finite(block[:, n:n + 7], block_lines, "FLASER", _POSE_FIELDS + ("ipc_ts",))
            ranges = rep117_from_raw(block[:, :n], no_return_at_or_above=self.no_return,
                                     invalid_below=0.0, invalid_values=(0.0,))
            poses = np.array(block[:, n:n + 6], order="C")
            ranges.flags.writeable = False  # rows are shared, read-only, by the scans
            poses.flags.writeable = False
            poses = poses.reshape(-1, 2, 3)
            a0, da = flaser_beam_geometry(n)
            a0 = a0 if self.angle_min is None else self.angle_min
            da = da if self.angle_increment is None else self.angle_increment
            tail = block[:, n + 6:].tolist()
            for j, i in enumerate(idx):
                ipc_ts, logger_ts = tail[j]
                scan = LaserScan(ranges[j], a0, da, ipc_ts, 0.0, self.no_return)
                host = rows[i][1][n + 9].decode("utf-8", "replace")
                out.append((lines[i], ScanRecord(scan, poses[j, 0], poses[j, 1], ipc_ts, host, logger_ts,
                                                 "FLASER")))
        return out

    def _robotlaser(self, rows: list[tuple[int, list[bytes]]]) -> list[tuple[int, Record]]:
        out: list[tuple[int, Record]] = []
        for line, tokens in rows:
            if len(tokens) < 10:
                raise self._fail(line, f"ROBOTLASER1 needs 7 laser settings and a beam count n, got "
                                       f"{len(tokens) - 1} field(s)")
            n = self._int(tokens[8], line, "ROBOTLASER1")
            if len(tokens) < n + 10:
                raise self._fail(line, f"ROBOTLASER1 with n = {n} needs {n} ranges and a remission count, "
                                       f"the line ends after {len(tokens) - 9} values")
            nrem = self._int(tokens[n + 9], line, "ROBOTLASER1 remissions")
            expected = n + nrem + 24
            if len(tokens) != expected:
                raise self._fail(line, f"ROBOTLASER1 with n = {n}, nrem = {nrem} needs {expected - 1} fields "
                                       f"({n} ranges, {nrem} remissions, 11 pose/velocity values, ipc_ts "
                                       f"host logger_ts), got {len(tokens) - 1}")
            if nrem not in (0, n):
                raise self._fail(line, f"ROBOTLASER1 has {nrem} remission values for {n} ranges "
                                       "(expected 0 or one per beam)")
            names = (_RL_HEAD + tuple(f"range {k + 1}" for k in range(n))
                     + tuple(f"remission {k + 1}" for k in range(nrem)) + _RL_TAIL + ("ipc_ts", "logger_ts"))
            batch = TokenBatch(self.path)
            batch.add(line, tokens[1:8] + tokens[9:9 + n] + tokens[n + 10:n + 10 + nrem]
                      + tokens[n + 10 + nrem:n + 22 + nrem] + tokens[-1:], label="ROBOTLASER1", fields=names)
            v = batch.floats()
            head, raw, rem, tail = v[:7], v[7:7 + n], v[7 + n:7 + n + nrem], v[7 + n + nrem:]
            self._check_finite(tail[None, :12], [line], "ROBOTLASER1", _RL_TAIL + ("ipc_ts",))
            self._check_finite(head[None, [1, 3, 4]], [line], "ROBOTLASER1",
                               ("start_angle", "angular_res", "max_range"))
            max_range = float(head[4])
            ranges = rep117_from_raw(raw, no_return_at_or_above=max_range, invalid_below=0.0,
                                     invalid_values=(0.0,))
            scan = LaserScan(ranges, float(head[1]), float(head[3]), float(tail[11]), 0.0, max_range,
                             rem if nrem else None)
            extra = dict(zip(EXTRA_KEYS, map(float, [head[0], head[5], head[6], *tail[6:11]])))
            extra["fov"] = float(head[2])
            host = tokens[-2].decode("utf-8", "replace")
            out.append((line, ScanRecord(scan, tail[0:3], tail[3:6], float(tail[11]), host, float(tail[12]),
                                         "ROBOTLASER1", extra)))
        return out
