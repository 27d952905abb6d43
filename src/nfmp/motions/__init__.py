"""Motion fields: explicit (time -> joint values); the implicit cost field comes later."""

from nfmp.motions.explicit import ExplicitMotionField

__all__ = ["ExplicitMotionField"]
