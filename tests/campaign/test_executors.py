"""Executors: local processes and a Dask LocalCluster give the same store as one process."""

from quadrecover.campaign import CampaignSpec, load_results, run_campaign, store_frames_equal
from quadrecover.campaign.fake import FakeFlight

SPEC = CampaignSpec(envelope="indoor", throws=24, seed=5, controller="ardupilot")


def serial_store(tmp_path):
    run_campaign(SPEC, tmp_path / "serial", fly=FakeFlight(SPEC), workers=1, progress=False)
    return load_results(tmp_path / "serial")


def test_process_executor_equals_serial(tmp_path):
    # a small delay makes the workers finish out of order
    run = run_campaign(SPEC, tmp_path / "proc", fly=FakeFlight(SPEC, delay=0.002), workers=2, progress=False)
    assert run.executor == "processes" and run.workers == 2
    assert store_frames_equal(load_results(tmp_path / "proc"), serial_store(tmp_path))


def test_dask_local_cluster_equals_local_executor(tmp_path):
    from dask.distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        run = run_campaign(
            SPEC,
            tmp_path / "dask",
            fly=FakeFlight(SPEC, delay=0.002),
            scheduler=cluster.scheduler_address,
            progress=False,
        )
    assert run.executor == "dask" and run.workers == 2
    assert store_frames_equal(load_results(tmp_path / "dask"), serial_store(tmp_path))
