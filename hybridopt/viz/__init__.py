"""Looking at gaits: meshcat playback (``meshcat_view``), figures (``figures``) and the playback data both share
(``playback``). matplotlib is used through ``matplotlib.figure.Figure`` only, so nothing here needs a display."""
