"""One module per GUI panel; each takes the studio's context (``app.context``) and adds its folder."""
