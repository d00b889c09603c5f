"""The live view: a local web page that shows a drive as it happens (extra `view`).

An adapter like `ros` and `logs`: the core knows nothing of it. `timeline` (pure) turns a
source's messages into items; `sources` feeds it from an in-process drive or a log, `ros_source`
from a ROS 2 graph; `server` (aiohttp) sends the items to the page over a websocket; `static`
holds the page and the uPlot copy it draws with (no CDN: it works offline).
"""
