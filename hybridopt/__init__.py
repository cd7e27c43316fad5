"""hybridopt: hybrid-system multiple-shooting trajectory optimization of legged gaits.

Layers, bottom up (lower layers never import upper ones): ``model`` (Robot, symbolic dynamics, MuJoCo twin) ←
``hybrid`` (domains, guards, resets) ← ``transcription`` ← ``solve`` ← ``cli``. ``gaitlib`` reads and writes gait
libraries with numpy and h5py only.
"""

__version__ = "0.1.0"
