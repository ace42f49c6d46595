"""Request and response bodies of the insight routes (:mod:`app.routes.insight`), beside :mod:`app.schemas`."""

from __future__ import annotations

from pydantic import BaseModel, Field

from app.schemas import RequestBody


class EditObject(RequestBody):
    """Change one object of the room while the episode runs."""

    object: int = Field(strict=True, ge=0, le=1000, description="the object's index (GET .../knowledge's `index`)")
    color: str | None = Field(None, max_length=40, description="its new colour (GET /api/vocabulary's colours)")
    shape: str | None = Field(None, max_length=40, description="its new shape, one of the agent's rooms' shapes")


class ObjectKind(BaseModel):
    shape: str
    color: str


class EditedObject(BaseModel):
    """What an edit changed: the object as it is now and as it was."""

    object: int
    shape: str
    color: str
    previous: ObjectKind
    episode: int
    step: int = Field(description="the step the edit was made at (the agent sees it from the next frame on)")


class ImaginationError(BaseModel):
    ahead: int = Field(description="steps ahead of the start step")
    own_state: float = Field(description="SimCore's err of the prediction from the agent's own state")
    other_room_state: float = Field(description="the same from the agent's state in another room")
    copy_current_frame: float = Field(description="the err of copying the start frame (nothing moves)")


class OtherRoom(BaseModel):
    seed: int
    steps: int = Field(description="steps the agent acted in that room before its state was taken")


class ImaginationReport(BaseModel):
    """Per step ahead, the error of the model's frames from the agent's own state and from another room's."""

    step: int = Field(description="the step whose state the imagination starts from")
    k: int
    actions: list[str]
    samples: int = Field(description="prior draws each error is averaged over")
    resolution: list[int] = Field(description="the modelled frame's [width, height] the errors are computed at")
    errors: list[ImaginationError]
    mean: dict[str, float] = Field(description="each error averaged over the k steps")
    state_gain: float = Field(description="mean other_room_state - mean own_state: what this room's state is worth")
    other_room: OtherRoom
    trained_overshoot: int = Field(description="the longest offset the simulation network was trained to predict")


class StepAttribution(BaseModel):
    step: int
    delta: float = Field(description="change in P(top answer) at the asked step when this step's frame is blanked")
    delta_truth: float | None = Field(description="the same for P(right answer); null without a ground truth")
    top_answer: str = Field(description="the top answer with this frame blanked")


class AttributionReport(BaseModel):
    """Which earlier steps the probe's answer at ``step`` rests on (occlusion, one frame at a time)."""

    step: int
    question: str
    method: str
    blank: str = Field(description="what a blanked frame is replaced by")
    top_answer: str
    p_top: float
    ground_truth: str | None
    p_truth: float | None
    steps: list[StepAttribution] = Field(description="one per blanked step, oldest first")
    window: list[int] = Field(description="the first and last step blanked")
    first_kept: int
    rerun_error: float = Field(description="largest |h, c| difference of the clean re-run from the kept state")
