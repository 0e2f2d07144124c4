"""The public SAVN / HOZ offline data ("Scene_Data"): import, export, precomputed features."""

from .format import export_savn, import_savn, scene_differences

__all__ = ["export_savn", "import_savn", "scene_differences"]
