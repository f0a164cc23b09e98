"""viser's control panel in a Playwright page or frame: its inputs by label, and signing in
with a ticket pasted into it."""

from __future__ import annotations

from playwright.sync_api import TimeoutError as PlaywrightTimeout


def viser_input(frame, label: str):  # type: ignore[no-untyped-def]
    """The input next to a label in viser's control panel."""
    return frame.locator(f"xpath=//label[normalize-space()='{label}']/ancestor::div[.//input]"
                         "[1]//input").first


def paste_ticket(frame, ticket: str, attempts: int = 3) -> None:  # type: ignore[no-untyped-def]
    """Paste ``ticket`` into the view's ticket field and wait for the replay's controls (a
    whole ticket pasted signs the view in). A paste made before viser's client had wired its
    inputs is lost (seen once in CI): while the ticket field is still there, paste it again,
    up to ``attempts`` times; once it is gone the sign-in is under way, and only the wait goes
    on (15 s an attempt)."""
    for attempt in range(attempts):
        field = viser_input(frame, "ticket")
        try:  # the field may go between count() and fill(): the sign-in took the last paste
            if field.count():
                field.fill("", timeout=5_000)
                field.fill(ticket, timeout=5_000)
            viser_input(frame, "run id").wait_for(timeout=15_000)
            return
        except PlaywrightTimeout:
            if attempt == attempts - 1:
                raise
