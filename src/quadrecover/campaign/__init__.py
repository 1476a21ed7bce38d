"""Throw campaigns: the paper's experiment (Sec. IV-B) at scale, Monte Carlo over seeded throws.

``run_campaign(spec, out_dir, workers=K | scheduler=ADDRESS, resume=...)`` flies throws
0 … N−1 of an envelope from one master seed and stores one row per throw
(``store`` documents the schema); ``load_results(dir)`` reads them back and
``load_scenario(dir, i)`` gives what is needed to fly throw i again.
"""

from .runner import CampaignRun, run_campaign
from .spec import CampaignSpec, read_spec, run_seed
from .store import ResultStore, load_results, load_scenario, store_frames_equal

__all__ = [
    "CampaignRun",
    "CampaignSpec",
    "ResultStore",
    "load_results",
    "load_scenario",
    "read_spec",
    "run_campaign",
    "run_seed",
    "store_frames_equal",
]
