"""Shared test helpers, imported one way: ``from tests.helpers.<module> import ...``.

- ``recipes``: ``make_recipe(**overrides)``, a minimal valid recipe as TOML text.
- ``stereo_scene``: a small rendered stereo pair with known depth, its calibration, raw frames.
- ``textures``: band-limited textures that are exact at any sub-pixel position.
- ``runfolder``: synthetic run folders (sweep and card) for the report tests.
- ``fake_rig``: an instant stage, a camera and a pipeline that encode depth, for the runner.
- ``stage``: a scripted byte transport, in-process simulators, the ``serve-sim`` subprocess.
- ``files``: the repository root, file hashes, the no-traceback check of a CLI message.

Fixtures live in the ``conftest.py`` of the folder that uses them; these modules hold no
fixtures, only functions and classes.
"""
