"""The application layer: composes the core stages with the I/O of the topic contract.

The offline command (``offline.process_bag``: a bag in, the session's results out, in one process) and
the nodes both run the stages through it: ``session.Session`` (one acquisition, scan by scan),
``records`` (the messages and status records of each stage's results, and their readers),
``sensor_feed.SensorFeed`` (sensor messages into the prealignment filter), ``priors`` (manual priors
and the prior's values on /tls/network/status) and ``ingest.CloudIngest`` (a PointCloud2 into the
ingest stage). ``core/`` imports nothing from here.
"""
