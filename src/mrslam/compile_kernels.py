"""``python -m mrslam.compile_kernels``: compile (or load) FastSLAM 2.0's Numba kernels now and
say so (``make run``'s set-up step). A module of its own, imported by nothing, so that running
it does not re-execute a module its package has already imported."""

from mrslam.slam.compiled import main

if __name__ == "__main__":
    main()
