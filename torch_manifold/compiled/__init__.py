"""The compiled part of the library: every numba loop (the ``[fast]`` extra), one module per concern.

Each module here is the machine-code twin of a plain torch computation elsewhere in the library, which stays the
reference (autograd, ``torch.func``, float32, CUDA, large batches) and is held equal to it by tests. The modules are
imported only through :func:`torch_manifold.jit.lazy_loop`, by a thin wrapper in the layer that uses them, so a
process that never takes a compiled path never imports numba; the helpers built by :func:`torch_manifold.jit.leaf`
allocate nothing and return no array (the caller passes every output and scratch array). The modules import one
another (``from .kinematics import ...``) and nothing else of the library but :mod:`torch_manifold.jit`.

Kinematics, task error, solver and walk (the sampler's tier, bottom to top):

* :mod:`.kinematics` - joint frames, end pose and geometric Jacobian of a chain, per row (:func:`~.kinematics.advance`,
  :func:`~.kinematics.times`, :func:`~.kinematics.row_kinematics`, :func:`~.kinematics.row_jacobian`). Used by
  :class:`torch_manifold.kinematics.numba_chain.NumbaChain`; torch reference :mod:`torch_manifold.kinematics.compiled`
  (numpy twin :mod:`torch_manifold.kinematics.numpy_chain`).
* :mod:`.task_error` - the end-link error (position, orientation ``log(R R*^T)`` with ``J_l^{-1}``) and its
  Jacobian per row (:func:`~.task_error.error_row`, :func:`~.task_error.rotation_log`). Used by
  :mod:`torch_manifold.tasks.fused_kernel` and :mod:`torch_manifold.tasks.planar`; torch reference
  :class:`torch_manifold.tasks.ChainTask` (:mod:`torch_manifold.tasks.chain`, numpy twin
  :mod:`torch_manifold.tasks.end_error_numpy`).
* :mod:`.linalg` - the damped least-squares step ``-J^T (J J^T + lam I)^{-1} r`` and the bordered null direction
  (an LU with partial pivoting). Used by :mod:`torch_manifold.solvers.linalg`, whose ``damped_step`` and
  ``null_direction`` are the torch reference.
* :mod:`.solve` - the masked damped-Newton loop of :func:`torch_manifold.solvers.solve` per row (steps, wrap and
  clip, limit holding, the ``freeze`` / ``halving`` / ``crossing`` rules) and the per-row pieces the walk shares.
  Used by :mod:`torch_manifold.solvers.compiled_solve`; torch reference :mod:`torch_manifold.solvers.least_squares`.
* :mod:`.walk` - the traversal's walker step (correction, acceptance, closure test, store, tangent, prediction),
  its first step and the path assembly. Used by :mod:`torch_manifold.sampling.compiled_walk`; torch reference
  :mod:`torch_manifold.sampling.tracer` and :mod:`torch_manifold.sampling.closure`.

Collision:

* :mod:`.clearance` - the collision model's smooth clearance (world, self, combined) and its gradient per
  configuration. Used by :mod:`torch_manifold.collision.compiled_clearance`; torch reference
  :mod:`torch_manifold.collision._kernels` (with autograd for the gradient; numpy twin
  :mod:`torch_manifold.collision._kernels_numpy`).

The GP field:

* :mod:`.gp_query` - the GP field at a few configurations: features, the kernel sums of ``phi`` and its gradient
  (one or two length-scales), the distance inversion and its gradient (twin of
  :meth:`torch_manifold.gp.ManifoldGP.query`'s torch path);
* :mod:`.gp_fit` - the exact dense fit: kernel features, the kernel matrix, its Cholesky factor with the jitter
  ladder, ``alpha`` and the median sample spacing (twin of :mod:`torch_manifold.gp.dense`);
* :mod:`.gp_project` - the safeguarded projection iteration of :func:`torch_manifold.projection.project` on the
  GP field (twin of its torch loop).

numba's disk cache is keyed by each function's file and checks only that file: a loop inlined from another module
(``inline="always"``) is not rebuilt when that module changes. After editing a module here in a source checkout,
delete ``torch_manifold/compiled/__pycache__/*.nbi`` and ``*.nbc`` and run ``python -m torch_manifold warmup``.
"""
