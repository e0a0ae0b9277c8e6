"""What only the tests and benchmarks use; the library never imports it.

- :mod:`sdn_drake.testing.systems`: hybrid test systems with known laws, and Drake
  demonstrators (the acrobot with Drake's controller, the cart-pole), with their scoring;
- :mod:`sdn_drake.testing.browser`: headless Chromium checks of reports and Meshcat replays
  (needs the ``test`` extra: selenium, and Debian's chromium);
- :mod:`sdn_drake.testing.cluster`: a local Ray cluster of separate node processes (needs the
  ``ray`` extra).
"""
