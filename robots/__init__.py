"""URDF files shipped with torch-manifold (installed as ``torch_manifold.robot_files``)."""
