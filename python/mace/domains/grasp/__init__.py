"""Shape from grasping (seed appendix A): infer an object's shape from where fingers stopped.

``mace.domains.get("grasp")`` is :data:`DOMAIN`, a :class:`GraspDomain`.
"""

from mace.domains.grasp.domain import DOMAIN, Grasp, GraspDomain

__all__ = ["DOMAIN", "Grasp", "GraspDomain"]
