"""Drake's log, as pydrake routes it to Python's ``logging`` (the "drake" logger)."""

import contextlib
import logging


@contextlib.contextmanager
def drake_info_held_back():
    """Holds back Drake's INFO and DEBUG messages for the duration (e.g. Clarabel's
    "returns InsufficientProgress", which the certificate searches expect and handle, or
    Meshcat's "listening for connections" from a server that is gone before anyone could
    connect); warnings and errors still show, and the level is restored even on error."""
    logger = logging.getLogger("drake")
    level = logger.level
    logger.setLevel(max(level, logging.WARNING))
    try:
        yield
    finally:
        logger.setLevel(level)
