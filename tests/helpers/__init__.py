"""Shared test helpers, imported by their full name: ``from tests.helpers.<module> import ...``
(or the module, ``from tests.helpers import runfolder``); the repository root is on sys.path.

- ``recipes``: ``make_recipe(**overrides)``, a minimal valid recipe as TOML text.
- ``stereo_scene``: a small rendered stereo pair with known depth, its calibration, raw frames.
- ``textures``: band-limited textures exact at any sub-pixel position, blurred noise.
- ``onnx_models``: tiny ONNX models with Depth Anything's signature.
- ``runfolder``: synthetic run folders (sweep and card) for the report tests.
- ``fake_rig``: an instant stage, a camera and a pipeline that encode depth, for the runner.
- ``stage``: a scripted byte transport, in-process simulators, the ``serve-sim`` subprocess.
- ``files``: the repository root, file hashes, ``ocfn`` in a subprocess, the no-traceback check.

Fixtures live in the ``conftest.py`` of the folder that uses them; these modules hold no
fixtures, only functions and classes.
"""
