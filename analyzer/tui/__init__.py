"""`servoshark view`: a termshark-like TUI over the frame index (DESIGN "TUI").

Flat modules, one job each: app.py (the App), one module per composite widget,
messages.py, and rows.py (what the list shows, no Textual import).
"""
