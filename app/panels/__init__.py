"""One module per GUI panel; each takes the studio and adds its folder."""
