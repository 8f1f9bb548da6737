"""`Result`: a solved scene as stored in result.json, and its reading and atomic writing."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
from pathlib import Path

FIELDS = (
    "scene",
    "tour",
    "task_configs",
    "intermediate_configs",
    "cycle_time",
    "flat",
    "position_error",
    "max_position_error",
    "objective",
    "collision_free",
    "min_clearance",
    "generations",
    "evaluations",
    "wall_time_s",
    "seed",
)
# Written only by the gradient-refined variants, after the fields above: `variant`
# ("ga+refine" or "memetic") and `refinement` (what the refinement did: "accepted: ...", or
# "rejected: ..." when the exact checker or E refused it and the GA's plan was kept).
OPTIONAL_FIELDS = ("variant", "refinement")


class ResultError(ValueError):
    """A result file that cannot be read: not JSON, missing keys, wrong types."""


@dataclasses.dataclass(frozen=True)
class Result:
    """A solution and what it scores. Units: seconds, world units, radians.

    tour: 1-based task ids in visiting order (the return to tour[0] is implied).
    task_configs: M rows of n angles, the configuration at tour[i].
    intermediate_configs: M blocks of r rows of n angles, between tour[i] and tour[i+1 mod M].
    cycle_time: eq. 7, s. flat: eq. 5 summed over all configurations. position_error: eq. 8
    (squared, unit square). objective: eq. 9. max_position_error, collision_free and
    min_clearance come from the exact checker (jaxbump.verify), never from the surface.
    """

    scene: str
    tour: list[int]
    task_configs: list[list[float]]
    intermediate_configs: list[list[list[float]]]
    cycle_time: float
    flat: float
    position_error: float
    max_position_error: float
    objective: float
    collision_free: bool
    min_clearance: float
    generations: int
    evaluations: int
    wall_time_s: float
    seed: int
    variant: str | None = None
    refinement: str | None = None

    one_based = True  # `tour` holds 1-based ids (read by jaxbump.verify)

    def to_dict(self) -> dict:
        doc = {f: getattr(self, f) for f in FIELDS}
        doc.update({f: getattr(self, f) for f in OPTIONAL_FIELDS if getattr(self, f) is not None})
        return doc

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def write(self, path) -> None:
        """Write atomically: a temporary file in the same folder, then a rename."""
        write_atomic(path, self.to_json() + "\n")


def write_atomic(path, data: str | bytes, *, durable: bool = True) -> None:
    """`data` (text or bytes) into `path` by way of a temporary file in the same folder (".NAME.
    ....tmp") and a rename: whoever opens `path` reads all of it or the file it replaced, never
    a part. `durable`: on disk (fsync) before the rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w" if isinstance(data, str) else "wb") as f:
            f.write(data)
            if durable:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_result(path) -> Result:
    """Read result.json. Raises ResultError naming the file and the key on any defect."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise ResultError(f"{path}: cannot read file: {err.strerror or err}") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ResultError(f"{path}: not valid JSON: {err}") from None
    if not isinstance(doc, dict):
        raise ResultError(f"{path}: expected a JSON object")
    missing = [f for f in FIELDS if f not in doc]
    if missing:
        raise ResultError(f"{path}: {missing[0]}: missing key")
    unknown = [k for k in doc if k not in FIELDS + OPTIONAL_FIELDS]
    if unknown:
        raise ResultError(f"{path}: {unknown[0]}: unknown key")

    def num(key):
        v = doc[key]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ResultError(f"{path}: {key}: expected a finite number, got {v!r}")
        return v

    def nested(key, depth):
        def ok(x, d):
            if d == 0:
                return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
            return isinstance(x, list) and all(ok(y, d - 1) for y in x)

        if not ok(doc[key], depth):
            raise ResultError(f"{path}: {key}: expected nested lists of numbers ({depth} deep)")
        return doc[key]

    tour = doc["tour"]
    if not isinstance(tour, list) or not all(
        isinstance(t, int) and not isinstance(t, bool) for t in tour
    ):
        raise ResultError(f"{path}: tour: expected a list of integer task ids")
    if not isinstance(doc["collision_free"], bool):
        raise ResultError(f"{path}: collision_free: expected true or false")
    if not isinstance(doc["scene"], str):
        raise ResultError(f"{path}: scene: expected a string")
    for key in OPTIONAL_FIELDS:
        if key in doc and not isinstance(doc[key], str):
            raise ResultError(f"{path}: {key}: expected a string")
    return Result(
        scene=doc["scene"],
        tour=tour,
        task_configs=nested("task_configs", 2),
        intermediate_configs=nested("intermediate_configs", 3),
        cycle_time=num("cycle_time"),
        flat=num("flat"),
        position_error=num("position_error"),
        max_position_error=num("max_position_error"),
        objective=num("objective"),
        collision_free=doc["collision_free"],
        min_clearance=num("min_clearance"),
        generations=int(num("generations")),
        evaluations=int(num("evaluations")),
        wall_time_s=num("wall_time_s"),
        seed=int(num("seed")),
        variant=doc.get("variant"),
        refinement=doc.get("refinement"),
    )
