"""Course (target trajectory) of the haptic guidance system: the ego lane's centreline.

One job per module:

* :mod:`.pieces` -- the geometric pieces (straight, arc, clothoid, polyline edge): a
  point's foot point on a piece, a piece's pose at a distance;
* :mod:`.locator` -- :class:`Locator`, the hinted O(1) projection that the control step
  calls every cycle, with :class:`Projection` and :class:`CourseStatus`;
* :mod:`.geometry` -- :class:`Course`: the reference line built from segments or a
  polyline, poses, projections, sections, parts and lanes;
* :mod:`.validation` -- :class:`CourseError` and the checks of course values.

A course's files (YAML, or a polyline's CSV) are read in the configuration package
(:func:`hgs_runtime.configuration.course_file.load_course`).

The pieces, the locator and the geometry are compiled with mypyc in the compiled build
(docs/development.md#compiled-build), so the projections of a control step run as native code;
``HGS_PURE_PYTHON=1`` runs the same source as Python.

May import: ``core`` (its conventions), ``values`` (how a wrong value is worded); never a file.
"""

from .validation import CourseError
from .geometry import Arc, Boundaries, Clothoid, Course, Part, Pose, Section, Straight, curvature_from_radius
from .locator import STATUS_BY_CODE, CourseStatus, Found, Locator, Projection

__all__ = [
    "Arc",
    "Boundaries",
    "Clothoid",
    "Course",
    "CourseError",
    "CourseStatus",
    "Found",
    "Locator",
    "Part",
    "Pose",
    "Projection",
    "STATUS_BY_CODE",
    "Section",
    "Straight",
    "curvature_from_radius",
]
