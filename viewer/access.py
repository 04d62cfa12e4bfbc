"""Who may see a gazewoz web UI (the WoZ console, the coding workstation): the access token.

On a loopback address (the default) every browser is let in. On any other address a token is
required (generated when not given): a browser without it is sent nothing of the session — no
controls, no scene, no images — only a box to enter the token; the token may also come with the
URL (``?token=...``, see ``viewer.scene.console_url``). An optional observer token admits
read-only viewers. ``TokenGate`` runs this for every browser that connects; it never imports
viser (it gets the server and its client handles from ``viewer.scene``).
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from viewer.scene import client_url_token

Role = Literal["wizard", "observer"]
MAX_TOKEN_TRIES = 5
MIN_TOKEN_CHARS = 16
"""A given token must be at least this long (a generated one is 22 characters, 128 random bits)."""


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class Access:
    """Who may see the console: anyone on a loopback address without tokens; else only browsers
    with the wizard token (``token``, generated when not given) or the observer token."""

    def __init__(self, host: str, token: str | None = None, observer_token: str | None = None) -> None:
        if token is not None and not token.strip():
            raise ValueError("the access token is empty")
        if observer_token is not None and (not observer_token.strip() or observer_token == token):
            raise ValueError("the observer token must be non-empty and differ from the wizard token")
        for what, given in (("access token", token), ("observer token", observer_token)):
            if given is not None and len(given) < MIN_TOKEN_CHARS:
                raise ValueError(
                    f"the {what} is too short ({len(given)} characters): give at least {MIN_TOKEN_CHARS}, "
                    "or leave it out for a generated one"
                )
        self.required = not is_loopback(host) or token is not None or observer_token is not None
        self.token = token or (secrets.token_urlsafe(16) if self.required else None)
        self.observer_token = observer_token

    def role_for(self, given: str | None) -> Role | None:
        """The role a token gives (None: no admission)."""
        if not self.required:
            return "wizard"
        if not given:
            return None
        if self.token and hmac.compare_digest(given.encode(), self.token.encode()):
            return "wizard"
        if self.observer_token and hmac.compare_digest(given.encode(), self.observer_token.encode()):
            return "observer"
        return None


@dataclass
class _Pending:
    client: Any
    widgets: list[Any]
    tries: int = 0


class TokenGate:
    """Admits each browser that connects to ``server`` (calling ``admit(client, role)`` under
    ``lock``) or asks it for the token first; after ``MAX_TOKEN_TRIES`` wrong ones it gives up."""

    def __init__(
        self,
        server: Any,
        access: Access,
        admit: Callable[[Any, Role], None],
        lock: threading.RLock,
        title: str = "gazewoz",
        on_leave: Callable[[Any], None] | None = None,
    ) -> None:
        self.server, self.access, self.admit, self.lock, self.title = server, access, admit, lock, title
        self.on_leave = on_leave
        self._pending: dict[int, _Pending] = {}
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(self._on_disconnect)

    def _on_connect(self, client: Any) -> None:
        with self.lock:
            # viser's Share button would open a tunnel to an outside host: never, not even on the token page
            client.gui.configure_theme(show_share_button=False, show_logo=False)
            given = client_url_token(self.server, client)
            role = self.access.role_for(given)
            if role is not None:
                self.admit(client, role)
            else:
                self._ask_token(client, wrong_url=given is not None)

    def _on_disconnect(self, client: Any) -> None:
        with self.lock:
            self._pending.pop(client.client_id, None)
            if self.on_leave is not None:
                self.on_leave(client)

    def _ask_token(self, client: Any, wrong_url: bool = False) -> None:
        gui = client.gui
        widgets = [gui.add_markdown(f"### {self.title}\nThis page needs its access token.")]
        if wrong_url:
            widgets.append(gui.add_markdown("<span style='color:#c00'>The token in the address is wrong.</span>"))
        text = gui.add_text("Access token", initial_value="")
        button = gui.add_button("Enter")
        widgets += [text, button]
        p = _Pending(client, widgets)
        self._pending[client.client_id] = p

        def submit(_e: Any) -> None:
            with self.lock:
                if client.client_id not in self._pending:
                    return
                role = self.access.role_for(text.value.strip())
                if role is not None:
                    for w in p.widgets:
                        w.remove()
                    del self._pending[client.client_id]
                    self.admit(client, role)
                    return
                p.tries += 1
                text.value = ""
                if p.tries >= MAX_TOKEN_TRIES:
                    for w in p.widgets:
                        w.remove()
                    del self._pending[client.client_id]
                    gui.add_markdown("Too many wrong tokens. Reload the page to try again.")
                else:
                    client.add_notification(
                        "Wrong token", f"{MAX_TOKEN_TRIES - p.tries} tries left", color="red", auto_close_seconds=3.0
                    )

        button.on_click(submit)
