"""The control cycle's stages, one module each, in the order a cycle runs them.

=============  ===================================================================
module         stage
=============  ===================================================================
``sense``      encoder counts → cable lengths and speeds (counter wrap, jumps), the
               A/D → contact force and load-cell tensions, the operator axes, and
               the plausibility checks
``estimate``   forward kinematics of the measured lengths, warm-started
``supervise``  the sensors against the model: the checks that latch a named fault
``decide``     the operator's input in the chosen command frame → the desired twist
``shape``      the desired twist made jerk-limited and phase-synchronised (ruckig),
               before the QP: the QP tracks the shaped twist, so the pose the check
               sees is the one driven
``qp``         one QP in the platform twist: the declared constraint blocks, their
               compiled fill, the solve, and a readable numpy reference
``check``      the exact (not linearised) check of the next commanded pose; its
               cable lengths are the set-points
``output``     set-points → drive counts
=============  ===================================================================

Each stage's compiled kernels take a few typed records of the controller's state
(:mod:`robocrane.control.core.state`: the one place that knows how the state is
laid out) and never allocate, raise or do I/O. ``statics`` holds the compiled
statics at a pose that several stages share. The per-cycle call through the stages
is :class:`robocrane.control.cycle.Cycle`; the modes, commands and device lifecycle
around it are :class:`robocrane.control.controller.Controller`.
"""
