"""The robot's messages: the typed meta schema and the arrays of every channel between stages.

One module every stage imports, so the episode protocol is written down once: each message names
the run's episode `index` (unique even if two episode ids repeat) and its `episode` id, and a
consumer starts afresh when the index changes. The runner validates each message's meta against
its port's schema when a stage reads it and when a stage writes it (a few microseconds for the
small ones), so a stage reads fields, never string keys of a dict.

Shape symbols: H, W the camera image; K detections per message; S the map's side; F frontiers;
P points of the oracle's path; V best views an objects message carries, L its looks (heading
sectors) of LH x LW; IH, IW the largest picture a VLM request carries (the request ring's `image`:
a bigger one is scaled down to fit, never cut).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from pipeline.ports import Array, Port


class Meta(BaseModel):
    model_config = ConfigDict(extra="forbid")


class EpisodeTag(Meta):
    index: int = Field(ge=-1)  # the run's episode index
    episode: str = ""  # the episode id of the episode file


class CameraMeta(Meta):
    """What a consumer needs to back-project a frame (the intrinsics follow from hfov and the size)."""

    hfov_deg: float = Field(gt=0, lt=180)
    height: float  # above the floor, m
    min_depth: float = Field(ge=0)
    max_depth: float = Field(gt=0)
    floor_y: float = 0.0


class LimitsMeta(Meta):
    """The robot's limits, as the sim announces them."""

    v_max: float = Field(gt=0)
    w_max: float = Field(gt=0)
    radius: float = Field(gt=0)


class StateMeta(EpisodeTag):
    step: int  # the sim's step id; a command answers the step it was computed from
    scene: str
    category: str  # the episode's goal category
    sim_time: float
    done: bool
    cmd_step: int  # the step id of the command last applied
    collided: bool
    acting: bool = False  # a discrete action is being carried out (the next one would cut it short)
    limits: LimitsMeta


class ObsMeta(StateMeta):
    camera: CameraMeta


Action = Literal["STOP", "MOVE_FORWARD", "TURN_LEFT", "TURN_RIGHT", "LOOK_UP", "LOOK_DOWN", "IDLE"]


class CmdMeta(Meta):
    step: int  # the state step this command was computed from (older ones are dropped)
    index: int  # the episode it is for
    action: Action | None = None  # a discrete action instead of the (v, w, pitch rate) array
    reason: str = ""  # why (a STOP's reason becomes the episode's end reason: "found", "explored")


class OraclePathMeta(EpisodeTag):
    n: int = Field(ge=0)  # points of the path array that are used


class DetectionsMeta(EpisodeTag):
    n: int = Field(ge=0)  # rows of boxes, scores and masks that are used
    labels: list[str]
    category: str
    target_labels: list[str]  # the detector's labels that match the episode's target
    camera: CameraMeta
    vocabulary: str = ""  # the detector's label set: coco, categories (the simulator's) or open (its queries)


class MapMeta(EpisodeTag):
    origin_xz: tuple[float, float]  # world (x, z) of the map's centre
    px_per_m: float = Field(gt=0)
    step: int = -1  # the sim step of the newest frame folded in


class FrontiersMeta(EpisodeTag):
    n: int = Field(ge=0)
    lengths_m: list[float]
    total: int = Field(ge=0)  # frontiers found (more than the channel holds, possibly)


class BestView(Meta):
    """The detection an object was best seen in (its highest-scored firm one): the frame, the box in
    that frame's pixels (x1, y1, x2, y2), its score; `row` its pixels' row in the objects message's
    `views` array (-1: not carried, e.g. beyond the V rows or the frame's pixels not kept)."""

    frame_id: int
    box: tuple[float, float, float, float]
    score: float
    row: int = -1


class MapObject(Meta):
    id: int
    label: str
    score: float
    centroid: tuple[float, float, float]
    n_views: int
    confirmed: bool
    blacklisted: bool
    provisional: bool
    goal: tuple[float, float] | None  # world (x, z) to approach
    # world (x, z) of the object itself: the mean of the points its goal is chosen from (what its
    # boxes show; the goal is their edge nearest the robot); None with the goal
    core: tuple[float, float] | None = None
    other_labels: list[str] = []  # the other labels detections voted for it, most votes first (competing labels)
    merged_ids: list[int] = []  # the objects merged into it (gone from the graph): a target's id may be among them
    best_view: BestView | None = None


class Look(Meta):
    """A frame the robot saw in one heading sector (row `row` of the objects message's `looks` array,
    scaled down): its frame id, the camera's pose (x, z, yaw, pitch), horizontal FoV and world height (y)."""

    frame_id: int
    pose: tuple[float, float, float, float]
    hfov_deg: float = Field(gt=0, lt=180)
    camera_y: float
    row: int = Field(ge=0)


class ObjectsMeta(EpisodeTag):
    objects: list[MapObject]
    total: int = Field(ge=0)
    target_labels: list[str] = []  # the detector's labels that match the episode's target
    vocabulary: str = ""  # the newest detections' vocabulary (coco, categories, open); "": none seen yet
    looks: list[Look] = []  # the `looks` rows in use, when the channel carries them


class GoalMeta(EpisodeTag):
    """What the planner asks of navigation: go to (x, z), spin in place, stop the episode, or wait."""

    id: int = Field(ge=0)  # a new id for each new goal; navigation's status names it
    kind: Literal["point", "spin", "stop", "idle"]
    x: float = 0.0
    z: float = 0.0
    tolerance_m: float = Field(default=0.1, gt=0)  # arrived within this of the (snapped) point
    reason: str = ""


class NavStatusMeta(EpisodeTag):
    """Navigation's report on the goal it follows."""

    goal_id: int
    state: Literal["idle", "planning", "following", "arrived", "unreachable", "recovering", "escaping", "spinning",
                   "stopped"]
    remaining_m: float = 0.0
    replans: int = 0
    bump_count: int = 0  # collisions with what the map did not show, this episode
    bumps: list[tuple[float, float]] = []  # where the newest of them were, (x, z), for the path stage


class PathMeta(EpisodeTag):
    """The path stage's polyline to a goal, which the nav stage follows."""

    goal_id: int
    status: Literal["ok", "unreachable", "start blocked"]
    n: int = Field(ge=0)  # points of the array used
    bumps: int = 0  # the bump count (nav's) it was planned around
    map_step: int = -1  # the newest map step the stage had looked at when it published
    replans: int = 0


VlmKind = Literal["synonyms", "choose", "verify"]
VlmError = Literal["expired", "superseded", "malformed", "refused", "timeout", "unavailable", "backend"]


class VlmImage(Meta):
    """The picture a request carries in its `image` array (shared memory, never in the meta): the used
    `h` x `w` corner of it; the frame it was drawn from; verify: the expanded box drawn in red, in the
    picture's pixels (x1, y1, x2, y2, inclusive), after any scaling to fit."""

    h: int = Field(gt=0)
    w: int = Field(gt=0)
    frame_id: int = -1
    box: tuple[int, int, int, int] | None = None
    scale: float = Field(default=1.0, gt=0)  # picture pixels per frame pixel (< 1: scaled down to fit)
    panels: int = Field(default=0, ge=0)  # choose: one numbered panel per candidate, row-major in a grid


class VlmRequestMeta(Meta):
    """A question for the VLM stage. `candidates` are what to choose among (choose: one description
    per frontier) or the one thing to verify (verify: a description of the candidate object);
    `points` their world (x, z), which only the `oracle` stand-in reads (a real VLM sees the image
    or the description). `image` set: the request's `image` array holds a picture (verify: the
    candidate's best view with its expanded box in red); `competing`: labels the candidate might be
    instead (its other votes, objects near it), for the prompt."""

    id: int = Field(ge=0)
    kind: VlmKind
    index: int  # the episode it is for
    target: str  # the goal category, as the episode names it
    text: str = ""  # extra context for the prompt (what the robot has seen so far)
    candidates: list[str] = []
    points: list[tuple[float, float]] = []
    deadline_ns: int  # CLOCK_MONOTONIC; a request still unanswered then is answered `expired`
    competing: list[str] = []
    image: VlmImage | None = None


class VlmAnswerMeta(Meta):
    id: int
    kind: VlmKind
    index: int
    synonyms: list[str] = []  # synonyms: the aliases proposed and confirmed
    p_yes: float | None = Field(default=None, ge=0, le=1)  # verify: P(yes) / (P(yes) + P(no))
    choice: int | None = None  # choose: the index of the chosen candidate
    probs: list[float] = []  # choose: a probability per candidate
    latency_ms: float = Field(ge=0)  # from the request's stamp to the answer
    backend: str = ""
    error: VlmError | None = None  # set: the fields above are the defined fallback, not an answer


class QueriesMeta(EpisodeTag):
    """Detector labels confirmed as names of the episode's target (the planner's synonyms step):
    the detector reads them as the target too, beside its own match of the name."""

    labels: list[str] = []


class FrameMeta(Meta):
    """A camera source's frame (stages.camera): RGB only, no depth, no pose, no episode."""

    index: int = Field(ge=0)  # frames the source delivered before this one (a gap: frames never published)
    stamp_s: float  # the source's time of the frame: a file's position in it, s; a live source's CLOCK_MONOTONIC
    loop: int = Field(default=0, ge=0)  # a looping file: times it started again before this frame
    dropped: int = Field(ge=0)  # frames read but never published, so far
    source: str = Field(max_length=120)  # what the source is: "file x.mp4", "device 0", "stream rtsp://..."


class TruthMeta(EpisodeTag):
    """Privileged: where the episode's goal objects really are (for the `oracle` VLM stand-in only)."""

    category: str
    objects: list[tuple[float, float]]  # world (x, z) of each goal object's centre
    radius_m: float  # a candidate this close to one of them is the target


POSE = Array("float64", (4,))  # x, z, yaw, pitch

STATE = Port(arrays={"pose": POSE}, meta=StateMeta)
OBS = Port(arrays={"rgb": Array("uint8", ("H", "W", 3)), "depth": Array("float32", ("H", "W")), "pose": POSE,
                   # the answer key, only when the channel declares it (for the `semantic` stand-in)
                   "instance": Array("int32", ("H", "W"), optional="masks"),
                   "category": Array("int32", ("H", "W"), optional="masks")},
           meta=ObsMeta)
CMD = Port(arrays={"cmd": Array("float64", (3,))}, meta=CmdMeta)  # v, w, pitch rate
ORACLE_PATH = Port(arrays={"path": Array("float64", ("P", 2))}, meta=OraclePathMeta)
DETECTIONS = Port(arrays={"boxes": Array("float32", ("K", 4)), "scores": Array("float32", ("K",)),
                          "masks": Array("bool", ("K", "H", "W")), "depth": Array("float32", ("H", "W")),
                          "pose": POSE},
                  meta=DetectionsMeta)
MAP = Port(arrays={n: Array("bool", ("S", "S")) for n in ("obstacles", "explored", "navigable")}, meta=MapMeta)
FRONTIERS = Port(arrays={"waypoints": Array("float64", ("F", 2))}, meta=FrontiersMeta)
# views: the best-view frames of the candidates (MapObject.best_view.row), when the channel declares them
# looks: the newest frame per heading sector, scaled down to LH x LW (ObjectsMeta.looks), for choose panels
OBJECTS = Port(arrays={"views": Array("uint8", ("V", "H", "W", 3), optional="views"),
                       "looks": Array("uint8", ("L", "LH", "LW", 3), optional="looks")}, meta=ObjectsMeta)
GOAL = Port(meta=GoalMeta)
NAV_STATUS = Port(meta=NavStatusMeta)
PATH = Port(arrays={"points": Array("float64", ("P", 2))}, meta=PathMeta)
# image: a request's picture (VlmRequestMeta.image says its used size), when the ring declares it
VLM_REQUESTS = Port(arrays={"image": Array("uint8", ("IH", "IW", 3), optional="images")}, meta=VlmRequestMeta,
                    kind="ring")
VLM_ANSWERS = Port(meta=VlmAnswerMeta, kind="ring")
TRUTH = Port(meta=TruthMeta)
FRAMES = Port(arrays={"rgb": Array("uint8", ("H", "W", 3))}, meta=FrameMeta)  # a camera source's RGB
QUERIES = Port(meta=QueriesMeta)
