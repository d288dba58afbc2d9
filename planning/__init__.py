"""planning: the numerical core — DDP on SE(3) with sclera and retina costs, tracking, validation, fitting.

Pure numerics (numpy, scipy, numba for the per-node loops): arrays in, frozen dataclasses and status enums
out; no I/O, no printing, never imports ``sim``. Units mm, s, rad.

State and tangent (``planning.lie``): x (18,) = [p, R row-major, v, ω] (body-frame twist, as sim/tool.py);
tangent δx (12,) = (δp, δθ, δv, δω) with x ⊕ δx = (p + δp, R·Exp(δθ), v + δv, ω + δω) (δp in world axes,
δθ a body-frame rotation). Control u (6,) = (f, τ), the body wrench.

API
- ``dynamics.RigidBodyDynamics(mass, inertia, dt)``: sim/tool.py's map with analytic A (N, 12, 12),
  B (N, 12, 6); ``LinearDynamics(A, B)`` for reference checks.
- ``costs``: residuals ``ControlEffort``, ``GoalPosition``, ``ZeroVelocity``, ``ScleraRCM``,
  ``RetinaHover``, ``Waypoints``, ``LinearResidual``; attach them with ``running`` / ``terminal`` /
  ``at_nodes`` into a ``Problem(dynamics, N, terms)``.
- ``problems``: ``reach_problem`` (navigation), ``vessel_problem`` + ``assign_waypoint_nodes`` (vessel
  following), ``tool_pose_through`` (an orientation whose axis passes through the port).
- ``ddp.solve(problem, x0, U0 | WarmStart | None, DDPConfig) -> DDPResult`` (X, U, k, K, cost,
  iterations, status ∈ DDPStatus {CONVERGED, MAX_ITERATIONS, DIVERGED, NON_FINITE});
  ``ddp.shift_warm_start(result)`` for receding-horizon replanning.
- ``control.TrackingController(plan, dynamics)`` and ``track(controller, plant, x0) -> TrackingReport``;
  ``control.PoseHold`` holds a reference pose.
- ``validation.validate_plan(plan, dt, PlanLimits, sclera_point, retina) -> ValidationReport(ok, reasons,
  metrics)`` (the sclera point (3,), or one per node (N+1, 3), as the problems take it);
  ``signed_clearance(points, retina)``.
- ``fitting.fit_sphere_ransac(points, RansacConfig) -> SphereFit``, ``fit_ellipsoid(points, RansacConfig)
  -> EllipsoidFit``, and the algebraic fits ``fit_sphere_algebraic`` / ``fit_ellipsoid_algebraic``.
"""
