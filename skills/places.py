"""remember_place and go_to_place: deliberative skills over long-term memory (section 2.1 of the AD paper).

remember_place learns where the robot is (its odometry pose) and stores it in long-term memory
as ``places/<name>`` (a ``Pose2D`` in the odometry frame). go_to_place recalls a place from
memory and drives there by activating ``navigate``; it succeeds or fails with it. Both are run
one at a time by ``deliberative_sequencer``; the record outlives the processes (``ad memory``
persists it), so a place learned before a restart is there after it.
"""

from __future__ import annotations

from pydantic import Field

from ad_arch import Level, Params, Skill, SkillKind, SkillState, from_sensor, register
from ad_arch.client import ActivationHandle
from ad_arch.errors import MemoryError_, RemoteError, RequestTimeout
from ad_arch.keys import check_name
from schemas.robot import Odometry, Pose2D
from skills.navigate import NavigateParams

MEMORY_TIMEOUT_S = 2.0


def place_path(name: str) -> str:
    return f"places/{check_name(name, 'place name')}"


class PlaceParams(Params):
    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$",
                      description="the place's name: letters, digits, '_', '-', '.'")


class GoToPlaceParams(PlaceParams):
    tolerance: float = Field(default=0.15, gt=0.0, le=2.0, description="success within this distance, m")


@register
class RememberPlace(Skill):
    name = "remember_place"
    level = Level.DELIBERATIVE
    kind = SkillKind.DELIBERATIVE
    params = PlaceParams
    inputs = {"odometry": from_sensor("odometry", Odometry)}
    # Rate-driven: the memory write waits for its answer, which a delivery-thread step must not.
    rate_hz = 10.0

    def on_activate(self, params: PlaceParams) -> None:
        self.place = params.name

    def step(self, odometry: Odometry | None) -> None:
        if odometry is None:
            return
        pose = Pose2D(x=odometry.x, y=odometry.y, theta=odometry.theta)
        try:
            record = self.memory.store(place_path(self.place), pose, timeout=MEMORY_TIMEOUT_S)
        except (MemoryError_, RemoteError, RequestTimeout) as exc:
            self.fail(f"could not store place {self.place!r} in long-term memory: {exc}")
            return
        self.succeed(detail=f"place {self.place!r} = ({pose.x:.3f}, {pose.y:.3f}, {pose.theta:.3f}) "
                            f"stored as version {record.version}")


@register
class GoToPlace(Skill):
    name = "go_to_place"
    level = Level.DELIBERATIVE
    kind = SkillKind.DELIBERATIVE
    params = GoToPlaceParams
    rate_hz = 2.0

    def on_activate(self, params: GoToPlaceParams) -> None:
        try:
            pose = self.memory.load(place_path(params.name), Pose2D, timeout=MEMORY_TIMEOUT_S)
        except (RemoteError, RequestTimeout) as exc:
            raise MemoryError_(f"long-term memory did not answer for place {params.name!r}: {exc}; "
                               "start it with `ad memory --dir DIR`") from exc
        if pose is None:
            raise MemoryError_(f"no place {params.name!r} in long-term memory; learn it first with "
                               f"remember_place name={params.name}")
        self.target = pose
        self.navigation: ActivationHandle = self.activate(
            "navigate", NavigateParams(x=pose.x, y=pose.y, tolerance=params.tolerance))
        self.report(detail=f"going to {params.name!r} at ({pose.x:.3f}, {pose.y:.3f})")

    def step(self) -> None:
        return None

    def on_child_stopped(self, child: str, state: SkillState, detail: str) -> None:
        error = self.navigation.final.error if self.navigation.final is not None else None
        if state is SkillState.SUCCEEDED:
            self.succeed(error=error, detail=f"arrived: {detail}")
        else:
            self.fail(f"navigate {state.value}: {detail}", error=error)
