"""Monte Carlo campaigns: many sampled flights of a scenario per controller, their metrics and
summary (``heli-campaign``). ``spec`` loads campaign files, ``sampling`` draws per-sample
seeds and scenarios, ``simulate`` flies vectorized batches, ``runner`` runs chunks in-process,
in worker processes or on Dask, ``results`` keeps Parquet chunks, ``report`` summarises,
``sitl_mode`` checks samples through the full SITL stack."""

from .results import ResultsError, open_results
from .runner import RunSummary, evaluate_samples, run_campaign, run_chunk
from .spec import Campaign, CampaignError, load_campaign, load_campaigns

__all__ = ["Campaign", "CampaignError", "ResultsError", "RunSummary", "evaluate_samples",
           "load_campaign", "load_campaigns", "open_results", "run_campaign", "run_chunk"]
