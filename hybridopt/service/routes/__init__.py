"""The HTTP routes of the service, by resource: the page and the server itself, the libraries, the jobs. Each
module adds its routes to the application :func:`hybridopt.service.app.create_app` builds.
"""
