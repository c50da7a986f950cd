"""Stopping a run in the middle, as a kill would: a progress callback that raises at an episode."""

from __future__ import annotations


class Stop(Exception):
    """Raised by the callback of :func:`stop_at` (never by a run itself)."""


def stop_at(episode: int):
    """A ``progress`` callback that raises :class:`Stop` when the run reports ``episode``."""

    def progress(done, *_):
        if done == episode:
            raise Stop

    return progress
