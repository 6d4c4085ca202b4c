"""Pictures of manifolds, fields and robots (matplotlib, headless-safe; ``pip install torch-manifold[viz]``).

Every ``plot_*`` function returns a :class:`matplotlib.figure.Figure` built without ``pyplot`` (no
window, no display needed), accepts ``ax=`` to draw into your own axes where that makes sense, and
writes a PNG with ``save="path.png"``.

* joint space: :func:`plot_samples`, :func:`plot_sampling_comparison`, :func:`order_along_curve`
* fields: :func:`field_grid`, :func:`plot_field`, :func:`plot_level_set`, :func:`plot_distance_field`,
  :func:`plot_manifold_fields`, :func:`draw_paths`
* robots: :func:`plot_planar_arm`, :func:`plot_robot`, :func:`robot_scene`, :func:`link_positions`
"""
from .fields import (
    FieldGrid,
    draw_paths,
    evaluate_field,
    field_grid,
    plot_distance_field,
    plot_field,
    plot_level_set,
    plot_manifold_fields,
)
from .joint_space import order_along_curve, pick_joints, plot_samples, plot_sampling_comparison
from .robot import RobotModel, link_positions, plot_planar_arm, plot_robot, robot_model, robot_scene

__all__ = [
    "FieldGrid",
    "RobotModel",
    "link_positions",
    "plot_planar_arm",
    "plot_robot",
    "robot_model",
    "robot_scene",
    "draw_paths",
    "evaluate_field",
    "field_grid",
    "order_along_curve",
    "pick_joints",
    "plot_distance_field",
    "plot_field",
    "plot_level_set",
    "plot_manifold_fields",
    "plot_samples",
    "plot_sampling_comparison",
]
