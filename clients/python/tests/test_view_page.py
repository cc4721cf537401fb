"""The live view's page as the package ships it (envopt/view/static/, read through
importlib.resources as the server reads it): index.html, the script and style it refers to,
and the HTTP server handing each of them out. No daemon: the page with a daemon behind it is
tested in tests/test_view.py."""

import re
import threading
import urllib.request

from envopt.view import Hub
from envopt.view.server import STATIC, ViewServer, static_file


def referenced(html: str) -> list[str]:
    """The files index.html loads (its ``src`` and ``href`` attributes)."""
    return re.findall(r'(?:src|href)="([^"]+)"', html)


def test_the_package_holds_the_page_and_every_file_it_refers_to():
    html = static_file("index.html").decode()
    names = referenced(html)
    assert "view.js" in names and "view.css" in names, names
    for name in names:
        assert static_file(name).strip(), f"static/{name} is empty"
        assert f"/{name}" in STATIC, f"index.html loads {name}, which the server does not serve"
    assert "<script>" not in html and "<style>" not in html, "the page's script and style live in view.js and view.css"


def test_the_server_hands_out_the_page_its_script_and_its_style():
    server = ViewServer("127.0.0.1", 0, Hub("default", "tcp/127.0.0.1:1"), threading.Event())
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    try:
        base = f"http://127.0.0.1:{server.server_address[1]}"
        for path, (name, ctype) in STATIC.items():
            with urllib.request.urlopen(base + path, timeout=5) as r:
                assert (r.status, r.headers["Content-Type"], r.read()) == (200, ctype, static_file(name)), path
    finally:
        server.shutdown()
        server.server_close()
        thread.join(5)
