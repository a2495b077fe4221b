"""A campaign's results on disk: Parquet chunks written atomically, so nothing finished is lost.

Layout of the output directory::

    campaign.json              the campaign (its scenario included) and its fingerprint
    chunks/chunk-000003.parquet  one row per (sample, controller) of chunk 3's samples

A chunk file appears whole or not at all (written to a temporary file in the same directory,
flushed, then renamed), so a campaign killed at any instant resumes by running only the chunks
whose file is missing. A directory holding another campaign's results (another fingerprint) is
refused rather than mixed. A sample that failed has its row, with ``status = "ERROR"`` and the
error in ``message``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from ..files import write_atomic
from .spec import Campaign, campaign_from_json, campaign_to_json

MANIFEST = "campaign.json"


class ResultsError(RuntimeError):
    """The output directory cannot hold (or does not hold) this campaign's results."""


class ResultStore:
    """The results of one campaign under ``out_dir`` (created, or reopened to resume)."""

    def __init__(self, out_dir: str | Path, campaign: Campaign):
        self.dir = Path(out_dir)
        self.campaign = campaign
        self.chunk_dir = self.dir / "chunks"
        self.chunk_dir.mkdir(parents=True, exist_ok=True)
        manifest = self.dir / MANIFEST
        if manifest.exists():
            old = json.loads(manifest.read_text())
            if old.get("fingerprint") != campaign.fingerprint:
                raise ResultsError(
                    f"{self.dir} holds results of another campaign ({old.get('name')!r}, "
                    f"fingerprint {old.get('fingerprint')}; this one is {campaign.name!r}, "
                    f"{campaign.fingerprint}): choose another output directory")
        else:
            text = json.dumps({"name": campaign.name, "fingerprint": campaign.fingerprint,
                               "campaign": json.loads(campaign_to_json(campaign))}, indent=1)
            write_atomic(manifest, lambda f: f.write(text.encode()))
        for stale in self.chunk_dir.glob("*.tmp"):  # a write interrupted by a kill
            stale.unlink(missing_ok=True)

    def chunk_path(self, chunk: int) -> Path:
        return self.chunk_dir / f"chunk-{chunk:06d}.parquet"

    def finished(self) -> set[int]:
        """Chunks whose file holds every row they should (one per sample and controller)."""
        done = set()
        per_sample = len(self.campaign.controllers)
        for chunk in range(self.campaign.n_chunks):
            path = self.chunk_path(chunk)
            if path.exists():
                want = len(self.campaign.chunk_samples(chunk)) * per_sample
                if pq.read_metadata(path).num_rows == want:
                    done.add(chunk)
        return done

    def write_chunk(self, chunk: int, rows: list[dict]) -> Path:
        # every row's columns (pyarrow takes them from the first row alone, and the first may
        # be a failure's row, without metrics)
        names = list(dict.fromkeys(k for r in rows for k in r))
        table = pa.Table.from_pylist([{k: r.get(k) for k in names} for r in rows])
        path = self.chunk_path(chunk)
        write_atomic(path, lambda f: pq.write_table(table, f))
        return path


def open_results(out_dir: str | Path) -> tuple[Campaign, pa.Table]:
    """The campaign saved in ``out_dir`` and every row written so far, ordered by sample and
    controller (the campaign's order)."""
    out = Path(out_dir)
    manifest = out / MANIFEST
    if not manifest.is_file():
        raise ResultsError(f"{out}: no {MANIFEST}: not a campaign output directory")
    campaign = campaign_from_json(json.dumps(json.loads(manifest.read_text())["campaign"]))
    files = sorted((out / "chunks").glob("chunk-*.parquet"))
    if not files:
        raise ResultsError(f"{out}: no finished chunk yet")
    table = pa.concat_tables([pq.read_table(f) for f in files], promote_options="default")
    order = {c: i for i, c in enumerate(campaign.controllers)}
    rank = [s * len(order) + order[c] for s, c in zip(table["sample"].to_pylist(),
                                                      table["controller"].to_pylist())]
    table = table.take(sorted(range(len(rank)), key=rank.__getitem__))
    return campaign, table
