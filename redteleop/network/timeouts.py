"""A site's waits (s), light to import: the command line shows them as defaults without
loading the network's code (``redteleop.network.link`` acts on them)."""

#: The watchdog's default timeout: a site holds after this long without a valid packet.
TIMEOUT = 0.05
#: A peer silent this long is gone: the site stops safely (``redteleop site --peer-timeout``).
#: Long against the watchdog's hold, which rides out a stall or a burst of losses; short
#: enough that a site does not run on alone.
PEER_TIMEOUT = 3.0
#: Before the other site's first packet the watchdog waits at least this long: the two
#: loops start at an agreed instant, but a loaded machine may start one of them late.
STARTUP = 1.0
