"""The web view of a running system (``ad web``), like rqt for ROS 2: a framework tool.

    observer.py   SystemObserver: the zenoh subscriptions and the state the page shows
    actions.py    the page's requests (activate, deactivate, the simulator's services), checked
    server.py     WebServer: the aiohttp app, the live WebSocket feed, per-browser latest-value slots
    cli.py        the ``ad web`` command
    static/       index.html, app.js, style.css: the page, plain files with no build step

It imports only ``ad_arch`` and ``schemas``; the simulator is reached through its keys.
"""
