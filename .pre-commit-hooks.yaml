# pre-commit hook for repositories that keep mission plans: validates each staged .plan / .waypoints file
# against a DTM and limits (README, "Validate"). The DTM and the limits are the user's, given as args:
#
#   repos:
#     - repo: <URL of nica-mission>
#       rev: <tag>
#       hooks:
#         - id: nica-mission-validate
#           args: [--dtm, dtm/, --clearance, "100", --max-turn, "60"]
#
# pre-commit passes the staged files after the args; validate checks them all and exits with the worst code
# (0 safe, 1 violations, 2 bad input), so an unsafe or unreadable plan stops the commit.
- id: nica-mission-validate
  name: validate mission plans against the terrain
  description: nica-mission validate on every staged .plan and .waypoints file
  entry: nica-mission validate --quiet
  language: python
  files: \.(plan|waypoints)$
  require_serial: true
