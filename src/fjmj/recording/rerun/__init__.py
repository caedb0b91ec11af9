"""The Rerun format: the .rrd writer with its blueprint (`writer`) and the viewer's launch
(`viewer`)."""
