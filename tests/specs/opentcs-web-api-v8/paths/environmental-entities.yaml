# SPDX-FileCopyrightText: The openTCS Authors
# SPDX-License-Identifier: CC-BY-4.0

paths:
  /environmentalEntities:
    get:
      tags:
        - Environmental Entities
      summary: Retrieves a set of environmental entities.
      responses:
        "200":
          description: Successful response
          content:
            application/json:
              schema:
                title: ArrayOfEnvironmentalEntityStates
                type: array
                items:
                  $ref: '../schemas/objects-states/environmental-entity.yaml#/components/schemas/EnvironmentalEntityState'
  /environmentalEntities/{NAME}:
    get:
      tags:
        - Environmental Entities
      summary: Retrieves the named environmental entity.
      parameters:
        - name: NAME
          in: path
          description: The name of the environmental entity.
          required: true
          schema:
            type: string
      responses:
        "200":
          description: Successful response
          content:
            application/json:
              schema:
                $ref: '../schemas/objects-states/environmental-entity.yaml#/components/schemas/EnvironmentalEntityState'
    post:
      tags:
        - Environmental Entities
      summary: Creates a new environmental entity with the given name.
      parameters:
        - name: NAME
          in: path
          description: The name of the environmental entity.
          required: true
          schema:
            type: string
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: "#/components/schemas/EnvironmentalEntity"
        description: The details of the environmental entity to be uploaded.
      responses:
        "200":
          description: Successful operation
          content:
            application/json:
              schema:
                $ref: '../schemas/objects-states/environmental-entity.yaml#/components/schemas/EnvironmentalEntityState'
        "400":
          description: The submitted environmental entity is invalid.
          content:
            application/json:
              schema:
                type: array
                items:
                  type: string
                  description: Details on the actual error.
                  example: Could not parse JSON input.
  /environmentalEntities/{NAME}/envelope:
    put:
      tags:
        - Environmental Entities
      summary: Updates the envelope of the named environmental entity.
      parameters:
        - name: NAME
          in: path
          description: The name of the environmental entity.
          required: true
          schema:
            type: string
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: "#/components/schemas/EnvironmentalEntityEnvelope"
        description: The new envelope for the environmental entity.
      responses:
        "200":
          description: Successful operation
        "400":
          description: The submitted envelope is invalid.
          content:
            application/json:
              schema:
                type: array
                items:
                  type: string
                  description: Details on the actual error.
                  example: Could not parse JSON input.
        "404":
          description: Referencing object that could not be found.
          content:
            application/json:
              schema:
                type: array
                items:
                  type: string
                  description: Details on the actual error.
                  example: Could not find environmental entity 'Some Entity 01'.
  /environmentalEntities/{NAME}/pose:
    put:
      tags:
        - Environmental Entities
      summary: Updates the pose of the named environmental entity.
      parameters:
        - name: NAME
          in: path
          description: The name of the environmental entity.
          required: true
          schema:
            type: string
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: "#/components/schemas/EnvironmentalEntityPose"
        description: The new pose for the environmental entity.
      responses:
        "200":
          description: Successful operation
        "400":
          description: The submitted pose is invalid.
          content:
            application/json:
              schema:
                type: array
                items:
                  type: string
                  description: Details on the actual error.
                  example: Could not parse JSON input.
        "404":
          description: Referencing object that could not be found.
          content:
            application/json:
              schema:
                type: array
                items:
                  type: string
                  description: Details on the actual error.
                  example: Could not find environmental entity 'Some Entity 01'.
  /environmentalEntities/{NAME}/integrationLevel:
    put:
      tags:
        - Environmental Entities
      summary: Updates the integration level of the named environmental entity.
      parameters:
        - name: NAME
          in: path
          description: The name of the environmental entity.
          required: true
          schema:
            type: string
        - name: newValue
          in: query
          description: The entity's new integration level.
          required: true
          example: TO_BE_RESPECTED
          schema:
            type: string
            enum:
              - TO_BE_RESPECTED
              - TO_BE_NOTICED
              - TO_BE_IGNORED
      responses:
        "200":
          description: Successful operation
        "400":
          description: The submitted integration level is invalid.
          content:
            application/json:
              schema:
                type: array
                items:
                  type: string
                  description: Details on the actual error.
                  example: Could not parse JSON input.
        "404":
          description: Referencing object that could not be found.
          content:
            application/json:
              schema:
                type: array
                items:
                  type: string
                  description: Details on the actual error.
                  example: Could not find environmental entity 'Some Entity 01'.
  /environmentalEntities/{NAME}/retired:
    put:
      tags:
        - Environmental Entities
      summary: Marks the named environmental entity as retired.
      parameters:
        - name: NAME
          in: path
          description: The name of the environmental entity.
          required: true
          schema:
            type: string
      responses:
        "200":
          description: Successful operation
        "404":
          description: Referencing object that could not be found.
          content:
            application/json:
              schema:
                type: array
                items:
                  type: string
                  description: Details on the actual error.
                  example: Could not find environmental entity 'Some Entity 01'.
components:
  schemas:
    EnvironmentalEntity:
      title: Environmental entity
      type: object
      properties:
        properties:
          type: object
          additionalProperties:
            type: string
        incompleteName:
          type: boolean
          description: Whether the name of the entity is considered to be incomplete. If
            set, the kernel will complete the name according to its configuration, e.g. by appending
            a suffix to it. It is recommended to set this, as names generated by the kernel can be
            guaranteed to be unique, while clients typically cannot guarantee this.
          default: false
        envelope:
          $ref: "#/components/schemas/EnvironmentalEntityEnvelope"
        pose:
          $ref: "#/components/schemas/EnvironmentalEntityPose"
        type:
          type: string
          description: This entity's type.
          enum:
            - OBJECT
            - ZONE
          default:
            - OBJECT
        integrationLevel:
          type: string
          enum:
            - TO_BE_IGNORED
            - TO_BE_NOTICED
            - TO_BE_RESPECTED
          default:
            - TO_BE_RESPECTED
          description: The entity's integration level.
        layout:
          type: object
          description: The information regarding the graphical representation of this entity.
          properties:
            layerId:
              type: integer
              example: 3
      required:
        - envelope
        - pose
    EnvironmentalEntityEnvelope:
      title: Envelope
      type: object
      properties:
        vertices:
          type: array
          description: The sequence of vertices this envelope consists of.
          items:
            $ref: "../schemas/objects-states/common.yaml#/components/schemas/Couple"
          example:
            - x: 1500
              y: 1750
            - x: 1600
              y: 1820
            - x: 1700
              y: 1890
      required:
        - vertices
    EnvironmentalEntityPose:
      type: object
      properties:
        position:
          nullable: false
          allOf:
            - $ref: "../schemas/objects-states/common.yaml#/components/schemas/Triple"
        orientationAngle:
          nullable: false
          type: number
          minimum: -360
          maximum: 360
      required:
        - position
        - orientationAngle
