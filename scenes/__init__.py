"""Test and benchmark scenes as Blender-free descriptions.

- :mod:`.description`: :class:`MeshObject`, :class:`SceneDescription`,
  :func:`to_solver_scene`, :func:`per_vertex` (numpy only).
- :mod:`.cornell`: :func:`cornell_box`.
- :mod:`.blender_build`: :func:`build` creates a description in the current ``bpy`` scene
  (imports ``bpy``; not imported here, so this package stays Blender-free).
"""
from .cornell import cornell_box
from .description import MeshObject, SceneDescription, per_vertex, to_solver_scene

__all__ = ["MeshObject", "SceneDescription", "cornell_box", "per_vertex", "to_solver_scene"]
