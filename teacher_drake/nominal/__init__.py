"""Nominal navigation policies: what the safety filter wraps as a black box.

All share ``teacher_drake.policy.NominalPolicy``: ``reset(trial)``, then
``act(obs) -> (a m/s^2, omega rad/s)`` every control step. RGB policies read
only ``obs.robot`` (frames, speed, goal from odometry); the expert alone reads
``obs.privileged`` and the scene's static map.

- ``expert``   (``expert.ExpertPolicy``): grid shortest path + pure pursuit; ignores the human.
- ``forward``  (``base.ForwardPolicy``): 0.75 m/s straight ahead, the hardware test's joystick.
- ``random``   (``base.RandomPolicy``): uniform commands, the learnability baseline.
- ``il``       (``il.ILPolicy``, ``il.train_il``): RGB behaviour cloning of the expert with DAgger.
- ``rl``       (``rl.RLPolicy``, ``rl.train_rl``): SAC on ``rl.NavigationEnv`` at 5 Hz.
- ``vint``     (``vint.VintPolicy``): a user's ViNT-style image-goal model (TorchScript/ONNX).

Build any of them by name or path with ``load_nominal`` (``registry``). The wing may import the world
(``teacher_drake.world``), the teacher's mathematics and the shared root modules below it; nothing above it.
"""

from teacher_drake.nominal.registry import load_nominal

__all__ = ["load_nominal"]
