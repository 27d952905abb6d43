"""``nfmp view``: a run's or a dataset's scenes, reconstructions, motions on the animated robot and every mode in a
Rerun recording (the ``view`` extra, ``rerun-sdk``), saved as ``.rrd``, served to a browser or shown in the native
viewer.

- :mod:`nfmp.view.content`: what is shown, as plain data (:class:`SceneRecord`, :class:`ViewContent`), gathered
  from a run, a dataset and a predictions file, with the checks that refuse a mismatched one (no rerun needed);
- :mod:`nfmp.view.robot`: the robot drawn from its URDF along a joint trajectory (link poses by Pinocchio);
- :mod:`nfmp.view.scenes`: one scene's entities: observation, reconstruction, verdict, weights, motions, modes;
- :mod:`nfmp.view.training`: the loss curves of ``log.jsonl`` and the embedding interpolation sequence;
- :mod:`nfmp.view.layout`: the blueprint (a tab per scene);
- :mod:`nfmp.view.recording`: the whole recording and where it goes (file, web viewer, native viewer).

Nothing imports rerun before a recording is made (:func:`require_rerun`), so the core works without the extra.
"""

from __future__ import annotations

from nfmp.errors import ConfigError

INSTALL_HINT = "pip install 'nfmp[view]'"


def require_rerun():
    """Import and return :mod:`rerun`, or raise :class:`ConfigError` naming the extra to install."""
    try:
        import rerun
    except ImportError:
        raise ConfigError(f"nfmp view records with Rerun (rerun-sdk), which is not installed; run: {INSTALL_HINT}") from None
    return rerun


__all__ = ["INSTALL_HINT", "require_rerun"]
