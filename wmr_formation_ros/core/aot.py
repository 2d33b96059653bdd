"""
Build the ahead-of-time compiled kernel extension ``_kernel_aot`` (numba ``pycc``).

``python -m wmr_formation_ros.core.warmup`` (run by ``make venv``; after a colcon
build, run it with the installed package) calls :func:`build`.  It compiles the
entry points :data:`.kernel.PUBLIC` of :mod:`.kernel` with the exact signatures
below into a CPython extension next to ``kernel.py``, together with
``source_hash()``, the hash of the ``kernel.py`` it was built from, and
``cpu_features()``, the instruction-set extensions of the CPU it was compiled for.
At run time :mod:`.kernel` loads the extension only when that hash matches its own
source and this CPU has those extensions, and then never imports numba.  Building
needs numba and a C compiler; running it needs neither.

Every array is C-contiguous float64 (``f8``), int64 (``i8``) or bool (``b1``)
of the given dimension; the callers in :mod:`.controllers`, :mod:`.plant`,
:mod:`.leader` and :mod:`.batch` pass exactly these (a wrong type raises
``TypeError``).
"""

import importlib.machinery
import os
import tempfile

A1, A2, A3, A4 = 'f8[::1]', 'f8[:, ::1]', 'f8[:, :, ::1]', 'f8[:, :, :, ::1]'
I1, B1, B2 = 'i8[::1]', 'b1[::1]', 'b1[:, ::1]'

SIGNATURES = {
    # inp, gains, form, centers, inv_width, mode, state, flags, w, out, valid
    'control_step': [A2, A2, A2, A2, A3, 'i8', A2, B2, A3, A2, B1],
    # c, p, v, u, t0, nsteps, dt, rk4
    'plant_advance': [A2, A2, A2, A2, 'f8', 'i8', 'f8', 'b1'],
    # c, p0, u0, u1, nsteps, dts, rk4, out
    'leader_trajectory': [A2, A2, 'f8', 'f8', I1, A1, 'b1', A2],
    # inp, out, gains, safety, nb, n_nb, info, state
    'safety_step': [A2, A2, A2, A2, A3, I1, A2, A2],
    # k0, k1, period, plant_nsteps, plant_dt, rk4, t_plant, world, ref, noise,
    # noise_scale, delay, drop, gains, form, centers, inv_width, mode, coeffs,
    # p, v, u_hold, dt_acc, hist, state, flags, w, inp, out, windows, acc, record,
    # rec_pose, rec_meas, rec2
    'run_batch_serial': ['i8', 'i8', 'f8', 'i8', 'f8', 'b1', A1, I1, A3, A3,
                         A2, I1, B2, A2, A3, A2, A3, 'i8', A2,
                         A2, A2, A2, A1, A3, A2, B2, A3, A2, A2, A2, A2, 'b1',
                         A3, A3, A4],
    # run_batch_serial's, then offsets, safety, trk, nb, n_nb, info, rec_safe
    'run_team_serial': ['i8', 'i8', 'f8', 'i8', 'f8', 'b1', A1, I1, A3, A3,
                        A2, I1, B2, A2, A3, A2, A3, 'i8', A2,
                        A2, A2, A2, A1, A3, A2, B2, A3, A2, A2, A2, A2, 'b1',
                        A3, A3, A4, I1, A2, A3, A3, I1, A2, A3],
}
MODULE = '_kernel_aot'


def extension_path(directory=None):
    """Where the extension of this interpreter lives (next to ``kernel.py``)."""
    directory = directory or os.path.dirname(os.path.abspath(__file__))
    return os.path.join(directory, MODULE + importlib.machinery.EXTENSION_SUFFIXES[0])


def build(directory=None, verbose=False):
    """
    Compile the extension into ``directory`` (default: this package); return its path.

    Raises ``ImportError`` without numba.  The kernels are compiled for this
    machine's CPU (``target_cpu='host'``, as numba's JIT does); copy the package
    to a different CPU model only with a rebuilt extension.
    """
    os.environ['WMR_FORMATION_NO_AOT'] = '1'   # compile from the source, not the old build
    try:
        from numba.pycc import CC
        from . import kernel
        if not kernel.jit():
            raise ImportError('numba is needed to build the kernel extension')
    finally:
        del os.environ['WMR_FORMATION_NO_AOT']
    import warnings
    directory = directory or os.path.dirname(os.path.abspath(__file__))
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter('ignore')   # pycc's pending-deprecation notice
        cc = CC(MODULE)
        cc.output_dir = tmp
        cc.verbose = verbose
        cc.target_cpu = 'host'
        for name in kernel.PUBLIC:
            sig = 'void({})'.format(', '.join(SIGNATURES[name]))
            cc.export(name, sig)(getattr(kernel, name).py_func)
        digest, features = kernel.source_hash(), kernel.cpu_features()

        def source_hash():
            return digest

        def cpu_features():
            return features

        cc.export('source_hash', 'i8()')(source_hash)
        cc.export('cpu_features', 'i8()')(cpu_features)
        cc.compile()
        built = extension_path(tmp)
        target = extension_path(directory)
        os.replace(built, target) if os.path.dirname(built) == os.path.dirname(target) \
            else _move(built, target)
    return target


def _move(src, dst):
    """Copy ``src`` over ``dst`` atomically (rename within the target directory)."""
    import shutil
    tmp = dst + '.tmp'
    shutil.copyfile(src, tmp)
    os.chmod(tmp, 0o755)
    os.replace(tmp, dst)
