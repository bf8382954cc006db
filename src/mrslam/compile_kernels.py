"""``python -m mrslam.compile_kernels``: build FastSLAM 2.0's kernels ahead of time now and say
so (:mod:`mrslam.slam.aot`; ``make run``'s set-up step). A module of its own, imported by
nothing, so that running it does not re-execute a module its package has already imported."""

from mrslam.slam.aot import main

if __name__ == "__main__":
    main()
