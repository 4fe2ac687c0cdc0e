"""The live driver: a participant's websocket, their session's messages and steps, the
schedule, the channel to the page, the group commits and the one timer every session shares
(``docs/architecture.md`` follows a press and a step through it)."""
