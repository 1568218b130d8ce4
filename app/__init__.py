"""DGform Studio browser app (viser). UI only: every computation is a call into ``dgform``."""
