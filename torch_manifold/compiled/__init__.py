"""The library's compiled loops (numba, the ``[fast]`` extra), one module per concern.

Each module here is the machine-code twin of a plain torch computation elsewhere in the library, which stays the
reference (autograd, ``torch.func``, float32, CUDA, large batches) and is held equal to it by tests. The modules are
imported only through :func:`torch_manifold.jit.lazy_loop`, so a process that never takes a compiled path never
imports numba; every function is built by :func:`torch_manifold.jit.leaf` (no allocation, no array returned: the
caller passes every output and scratch array).

* :mod:`.gp_query` - the GP field at a few configurations: features, the kernel sums of ``phi`` and its gradient
  (one or two length-scales), the distance inversion and its gradient (twin of
  :meth:`torch_manifold.gp.ManifoldGP.query`'s torch path);
* :mod:`.gp_fit` - the exact dense fit: kernel features, the kernel matrix, its Cholesky factor with the jitter
  ladder, ``alpha`` and the median sample spacing (twin of :mod:`torch_manifold.gp.dense`);
* :mod:`.gp_project` - the safeguarded projection iteration of :func:`torch_manifold.projection.project` on the
  GP field (twin of its torch loop).

The older loops of the sampler, solver, kinematics and collision layers still live beside their twins in their own
subpackages (``_numba_*`` modules); they are to move here.
"""
