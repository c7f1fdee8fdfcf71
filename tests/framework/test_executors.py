def test_workers_are_pinned_one_per_core_only_when_there_are_several() -> None:
    import os

    from mcabench.executors.process import worker_cpus

    cores = sorted(os.sched_getaffinity(0))
    assert worker_cpus(1) == [None]  # one worker: the scheduler places it
    if len(cores) >= 2:
        assert worker_cpus(2) == cores[:2]
    assert worker_cpus(len(cores) + 1) == [None] * (len(cores) + 1)
