# SPDX-FileCopyrightText: The openTCS Authors
# SPDX-License-Identifier: CC-BY-4.0

paths:
  /kernel:
    delete:
      tags:
        - Kernel Administration
      summary: Shuts down the kernel
      description: >-
        Shuts down the kernel.
      responses:
        "200":
          description: Kernel shut down successful.
        "403":
          description: Access forbidden.
  /kernel/version:
    get:
      tags:
        - Kernel Administration
      summary: Returns the current kernel version
      description: >-
        Returns the current kernel version
      responses:
        "200":
          description: Successful response
          content:
            application/json:
              schema:
                $ref: "#/components/schemas/Version"
components:
  schemas:
    Version:
      title: Version
      type: object
      additionalProperties: false
      properties:
        baselineVersion:
          type: string
          example: "6.6.0"
        customizationName:
          type: string
          example: "MyOpenTCS"
        customizationVersion:
          type: string
          example: "1.2.3"
      required:
        - baselineVersion
        - customizationName
        - customizationVersion
