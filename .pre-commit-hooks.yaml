# quama-dose as a pre-commit hook (https://pre-commit.com): the framework builds the
# `quama-dose` binary from this repository with cargo (language: rust). A recipe repository
# adopts it in its .pre-commit-config.yaml:
#
#   repos:
#     - repo: https://github.com/quama-dose/quama-dose
#       rev: v0.1.0
#       hooks:
#         - id: quama-dose-validate
#           files: ^recipes/          # optional: where the recipes are
- id: quama-dose-validate
  name: quama-dose validate
  description: Checks quama-dose recipe, profile and station files; reports every problem with its file, line and column.
  entry: quama-dose validate
  language: rust
  files: \.ya?ml$
  # Dotfiles and dot folders (.pre-commit-config.yaml, .github/) are not quama-dose files.
  exclude: (^|/)\.
