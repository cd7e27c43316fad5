"""rl_consumer: train a Unitree G1 running policy in MuJoCo with rsl-rl's PPO from a hybridopt gait library.

CLF-guided rewards after "Chasing Stability: Humanoid Running via CLF Guided RL" (arXiv 2509.19573). The pieces:

- ``task``: the library, the problem it stores (output definitions), the robot and its MuJoCo twin
- ``backend``: the physics (MuJoCo's batched C simulation) behind a small reset/step/state interface;
  ``warp_backend``: the same on mujoco-warp (GPU, or warp's CPU device); ``distributed``: multi-process PPO
- ``reference``: the library in torch, batched (gait clock, domains, mirroring, command bending)
- ``outputs``: the same outputs measured on the simulator; ``clf``: V = ηᵀPη; ``rewards``: the paper's terms
- ``observations``, ``commands`` (+ the straight-running PD layer), ``randomization``, ``resets``
- ``env``: the rsl-rl VecEnv; ``config``: every setting; ``train`` / ``play`` / ``evaluate`` / ``export`` / ``video``
- ``synthetic``: a made-up G1 library with the real schema, for tests before the optimizer's library exists
"""
