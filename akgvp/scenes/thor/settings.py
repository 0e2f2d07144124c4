"""Settings of an AI2-THOR collection run (one pydantic model, read from YAML or flags)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ...constants import VISIBILITY_DISTANCE
from ...errors import InputError, from_validation
from ...fields import Float, Int
from ...io import read_yaml


class ThorSettings(BaseModel):
    """How the collector drives ``ai2thor.controller.Controller`` over each FloorPlan."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    grid_size: Float = Field(0.25, gt=0, description="Grid step in metres (gridSize; public data: 0.25).")
    fov: Float = Field(90.0, gt=0, lt=180, description="Camera field of view in degrees (fieldOfView).")
    width: Int = Field(224, ge=1, le=4096, description="Frame width in pixels.")
    height: Int = Field(224, ge=1, le=4096, description="Frame height in pixels.")
    visibility_distance: Float = Field(
        VISIBILITY_DISTANCE, gt=0, description="visibilityDistance in metres: objects farther are not 'visible'."
    )
    platform: Literal["CloudRendering", "Linux64", "OSXIntel64", "auto"] = Field(
        "CloudRendering", description="AI2-THOR platform: CloudRendering (headless, Vulkan), Linux64 (X11), or auto."
    )
    x_display: str | None = Field(None, description="X display for Linux64, e.g. ':0' (None: $DISPLAY).")
    gpu_device: Int | None = Field(None, ge=0, description="GPU index for CloudRendering (None: the default).")
    local_executable_path: str | None = Field(
        None, description="Path to a Unity build already on disk (skips the download)."
    )
    commit_id: str | None = Field(None, description="AI2-THOR build commit to use (None: the package default).")
    server_timeout: Float = Field(100.0, gt=0, description="Seconds to wait for the Unity process per action.")
    start_timeout: Float = Field(300.0, gt=0, description="Seconds to wait for the Unity process to start.")

    def controller_kwargs(self) -> dict:
        """Keyword arguments of ``ai2thor.controller.Controller`` (the platform as a class)."""
        kw: dict = {
            "agentMode": "default", "gridSize": self.grid_size, "snapToGrid": False,
            "rotateStepDegrees": 45, "visibilityDistance": self.visibility_distance,
            "fieldOfView": self.fov, "width": self.width, "height": self.height,
            "renderDepthImage": False, "renderInstanceSegmentation": False,
            "server_timeout": self.server_timeout, "server_start_timeout": self.start_timeout,
        }
        if self.platform != "auto":
            import ai2thor.platform

            kw["platform"] = getattr(ai2thor.platform, self.platform)
        optional = {"x_display": self.x_display, "gpu_device": self.gpu_device,
                    "local_executable_path": self.local_executable_path, "commit_id": self.commit_id}
        kw.update({k: v for k, v in optional.items() if v is not None})
        return kw


def load_settings(path: str | Path | None, defaults: dict | None = None, **overrides) -> ThorSettings:
    """``defaults`` (e.g. the profile's grid and image size), then a YAML file, then the non-None
    ``overrides`` (CLI flags), validated as :class:`ThorSettings`."""
    data: dict = dict(defaults or {})
    if path is not None:
        path = Path(path)
        loaded = read_yaml(path, "a YAML file of ThorSettings") or {}
        if not isinstance(loaded, dict):
            raise InputError(path, "(top level)", "a mapping of ThorSettings fields", type(loaded).__name__)
        data.update(loaded)
    data.update({k: v for k, v in overrides.items() if v is not None})
    try:
        return ThorSettings(**data)
    except ValidationError as e:
        raise from_validation(path, e, model=ThorSettings) from None
