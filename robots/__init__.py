"""URDFs shipped with fleet (installed as the package data ``fleet.robots_data``)."""
