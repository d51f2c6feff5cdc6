"""One progress bar for every long job: a tqdm bar on stderr with elapsed time and ETA, weighted by each item's
expected cost so that the ETA is a time estimate and not a count of items."""

from __future__ import annotations


def progress_bar(total: float, *, initial: float = 0.0, desc: str, disable: bool = False, unit: str = "it"):
    """A tqdm bar over ``total`` cost units (``initial`` already done): ``desc: 42%|####| [01:02<01:25, runs
    5/12, failed=0]`` (set the postfix with ``bar.set_postfix_str``)."""
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, desc=desc, disable=disable, dynamic_ncols=True, unit=unit,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}{postfix}]")


__all__ = ["progress_bar"]
