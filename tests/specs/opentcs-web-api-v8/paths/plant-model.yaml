# SPDX-FileCopyrightText: The openTCS Authors
# SPDX-License-Identifier: CC-BY-4.0

paths:
  /plantModel:
    get:
      tags:
        - Plant Models
      summary: Retrieves the currently loaded plant model.
      responses:
        "200":
          description: Successful response
          content:
            application/json:
              schema:
                $ref: '../schemas/plant-model.yaml#/components/schemas/PlantModelState'
              examples:
                plantModel:
                  $ref: '../examples/response-examples.yaml#/components/examples/plantModelExample'
    put:
      tags:
        - Plant Models
      summary: Uploads a new plant model with the given information.
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: "#/components/schemas/PlantModel"
        description: The details of the plant model to be uploaded.
      responses:
        "200":
          description: Successful operation
        "400":
          description: The submitted plant model is invalid.
          content:
            application/json:
              schema:
                type: array
                items:
                  type: string
                  description: Details on the actual error.
                  example: Could not parse JSON input.
  /plantModel/topologyUpdateRequest:
    post:
      tags:
        - Plant Models
      summary: Triggers an update of the routing topology.
      description: ""
      requestBody:
        required: false
        content:
          application/json:
            schema:
              $ref: "#/components/schemas/TopologyUpdateRequest"
      responses:
        "200":
          description: Successful response.
        "404":
          description: Referencing object that could not be found.
          content:
            application/json:
              schema:
                type: array
                items:
                  type: string
                  description: Details on the actual error.
                  example: Could not find path 'Path-BA'.
components:
  schemas:
    PlantModel:
      title: Plant model
      type: object
      properties:
        name:
          type: string
          description: The plant model's name.
          example: Plant Model 01
        points:
          type: array
          description: The plant model's points.
          items:
            $ref: "#/components/schemas/PlantModelPoint"
          example:
            - name: "Point-A"
              position:
                x: 15000
                y: 20000
                z: 0
              vehicleOrientationAngle: 90
              type: "HALT_POSITION"
              layout:
                position:
                  x: 15000
                  y: 20000
                labelOffset:
                  x: 10
                  y: 10
                layerId: 0
              maxVehicleBoundingBox:
                length: 1000
                width: 1000
                height: 1000
                referenceOffset:
                  x: 0
                  y: 0
              properties:
                - name: isExampleProperty
                  value: true
            - name: "Point-B"
              position:
                x: 30000
                y: 20000
                z: 0
              vehicleOrientationAngle: 90
              type: "HALT_POSITION"
              layout:
                position:
                  x: 30000
                  y: 20000
                labelOffset:
                  x: 10
                  y: 10
                layerId: 0
              maxVehicleBoundingBox:
                length: 1000
                width: 1000
                height: 1000
                referenceOffset:
                  x: 0
                  y: 0
              properties:
                - name: isExampleProperty
                  value: true
            - name: "Point-C"
              position:
                x: 10000
                y: 30000
                z: 0
              vehicleOrientationAngle: "NaN"
              type: "HALT_POSITION"
              layout:
                position:
                  x: 10000
                  y: 30000
                labelOffset:
                  x: 10
                  y: 10
                layerId: 0
              maxVehicleBoundingBox:
                length: 1000
                width: 1000
                height: 1000
                referenceOffset:
                  x: 0
                  y: 0
            - name: "Point-D"
              position:
                x: 25000
                y: 30000
                z: 0
              vehicleOrientationAngle: "NaN"
              type: "HALT_POSITION"
              layout:
                position:
                  x: 25000
                  y: 30000
                labelOffset:
                  x: 10
                  y: 10
                layerId: 0
              maxVehicleBoundingBox:
                length: 1000
                width: 1000
                height: 1000
                referenceOffset:
                  x: 0
                  y: 0
        paths:
          type: array
          description: The plant model's paths.
          items:
            $ref: "#/components/schemas/PlantModelPath"
          example:
            - name: "Path-AB"
              srcPointName: "Point-A"
              destPointName: "Point-B"
              maxVelocity: 2500
              maxReverseVelocity: 2500
              locked: false
              layout:
                connectionType: "DIRECT"
                layerId: 0
              properties:
                - name: pathPropertyKey
                  value: exampleValue
            - name: "Path-BC"
              srcPointName: "Point-B"
              destPointName: "Point-C"
              maxVelocity: 2500
              maxReverseVelocity: 2500
              layout:
                connectionType: "DIRECT"
                layerId: 0
            - name: "Path-CA"
              srcPointName: "Point-C"
              destPointName: "Point-A"
              maxVelocity: 2500
              maxReverseVelocity: 2500
              layout:
                connectionType: "DIRECT"
                layerId: 0
            - name: "Path-CD"
              srcPointName: "Point-C"
              destPointName: "Point-D"
              maxVelocity: 1500
              maxReverseVelocity: 1000
              layout:
                connectionType: "DIRECT"
                layerId: 0
            - name: "Path-DA"
              srcPointName: "Point-D"
              destPointName: "Point-A"
              maxVelocity: 2500
              maxReverseVelocity: 2500
              layout:
                connectionType: "DIRECT"
                layerId: 0
            - name: "Path-DB"
              srcPointName: "Point-D"
              destPointName: "Point-B"
              maxVelocity: 2500
              maxReverseVelocity: 2500
              layout:
                connectionType: "DIRECT"
                layerId: 0
        locationTypes:
          type: array
          description: The plant model's location types.
          items:
            $ref: "#/components/schemas/PlantModelLocationType"
          example:
            - name: "Transfer-station"
              allowedOperations:
                - Load cargo
                - Unload cargo
              allowedPeripheralOperations:
                - Open door
                - Close door
              layout:
                locationRepresentation: "LOAD_TRANSFER_GENERIC"
              properties:
                - name: "locationTypePropertyKey"
                  value: "locationTypePropertyValue"
            - name: "Working-station"
              allowedOperations:
                - Cut
                - Drill
              layout:
                locationRepresentation: "WORKING_GENERIC"
        locations:
          type: array
          description: The plant model's locations.
          items:
            $ref: "#/components/schemas/PlantModelLocation"
          example:
            - name: "Storage 01"
              typeName: "Transfer-station"
              position:
                x: 15000
                y: 10000
                z: 0
              links:
                - pointName: "Point-A"
              locked: false
              layout:
                position:
                  x: 15000
                  y: 10000
                labelOffset:
                  x: 10
                  y: 10
                locationRepresentation: "LOAD_TRANSFER_ALT_1"
                layerId: 0
            - name: "Storage 02"
              typeName: "Transfer-station"
              position:
                x: 30000
                y: 10000
                z: 0
              links:
                - pointName: "Point-B"
              locked: false
              layout:
                position:
                  x: 30000
                  y: 10000
                labelOffset:
                  x: 10
                  y: 10
                layerId: 0
            - name: "Workshop"
              typeName: "Working-station"
              position:
                x: 35000
                y: 30000
                z: 0
              links:
                - pointName: "Point-D"
              locked: false
              layout:
                position:
                  x: 35000
                  y: 30000
                labelOffset:
                  x: 10
                  y: 10
                layerId: 0
            - name: "Loading Bay"
              typeName: "Transfer-station"
              position:
                x: 0
                y: 30000
                z: 0
              links:
                - pointName: "Point-C"
              locked: false
              layout:
                position:
                  x: 0
                  y: 30000
                labelOffset:
                  x: 10
                  y: 10
                layerId: 0
        blocks:
          type: array
          description: The plant model's blocks.
          items:
            $ref: "#/components/schemas/PlantModelBlock"
          example:
            - name: "Block-01"
              type: "SINGLE_VEHICLE_ONLY"
              memberNames:
                - Path-BC
                - Path-DA
              layout:
                color: "#FF0000"
        vehicles:
          type: array
          description: The plant model's vehicles.
          items:
            $ref: "#/components/schemas/PlantModelVehicle"
          example:
            - name: "Vehicle-01"
              boundingBox:
                length: 1000
                width: 1000
                height: 1000
                referenceOffset:
                  x: 0
                  y: 0
              energyLevelCritical: 15
              energyLevelGood: 50
              energyLevelFullyRecharged: 97
              energyLevelSufficientlyRecharged: 75
              maxVelocity: 1500
              maxReverseVelocity: 750
              layout:
                routeColor: "#00FF00"
            - name: "Vehicle-02"
              boundingBox:
                length: 1000
                width: 1000
                height: 1000
                referenceOffset:
                  x: 0
                  y: 0
              energyLevelCritical: 15
              energyLevelGood: 50
              energyLevelFullyRecharged: 97
              energyLevelSufficientlyRecharged: 75
              maxVelocity: 1500
              maxReverseVelocity: 750
              layout:
                routeColor: "#550055"
        visualLayout:
          $ref: "#/components/schemas/PlantModelVisualLayout"
        properties:
          type: array
          description: The plant model's properties.
          items:
            example:
              name: "modelPropertyExample"
              value: "value"
      required:
        - name
    PlantModelPoint:
      title: Point
      type: object
      properties:
        name:
          type: string
          description: This point's name.
          example: some point
        position:
          $ref: "#/components/schemas/PlantModelTriple"
        vehicleOrientationAngle:
          oneOf:
            - type: string
            - type: number
              format: double
          description: >-
            The vehicle's (assumed) orientation angle (-360..360) when it is at this position.
            May be a string ("NaN") if an orientation angle is not defined for this point.
          example: 73.3
        type:
          type: string
          description: This point's type.
          enum:
            - HALT_POSITION
            - PARK_POSITION
        vehicleEnvelopes:
          type: array
          description: A map of envelope keys to envelopes that vehicles located at this point may occupy.
          items:
            $ref: "#/components/schemas/PlantModelEnvelope"
        maxVehicleBoundingBox:
          $ref: "../schemas/common.yaml#/components/schemas/BoundingBox"
        layout:
          type: object
          description: Describes the graphical representation of this point.
          properties:
            position:
              $ref: "../schemas/common.yaml#/components/schemas/PlantModelCouple"
            labelOffset:
              $ref: "../schemas/common.yaml#/components/schemas/PlantModelCouple"
            layerId:
              type: integer
              example: 3
        properties:
          type: object
          additionalProperties:
            type: string
          description: The object's additional properties.
          example:
            key1: value1
            key2: value2
      required:
        - name
    PlantModelPath:
      title: Path
      type: object
      properties:
        name:
          type: string
          description: This path's name.
          example: some path
        srcPointName:
          type: string
          description: The point name this path originates in.
          example: some point
        destPointName:
          type: string
          description: The point name this path ends in.
          example: another point
        length:
          type: integer
          format: int64
          description: This path's length (in mm).
          example: 1300
        maxVelocity:
          type: integer
          description: >-
            The absolute maximum allowed forward velocity on this path (in mm/s).
            A value of 0 (default) means forward movement is not allowed on this path.
          example: 1000
        maxReverseVelocity:
          type: integer
          description: >-
            The absolute maximum allowed reverse velocity on this path (in mm/s).
            A value of 0 (default) means reverse movement is not allowed on this path.
          example: 300
        peripheralOperations:
          type: array
          description: The peripheral operations to be performed when a vehicle travels along this path.
          items:
            type: object
            properties:
              operation:
                type: string
                example: some operation
              locationName:
                type: string
                example: some location
              executionTrigger:
                type: string
                enum:
                  - AFTER_ALLOCATION
                  - AFTER_MOVEMENT
              completionRequired:
                type: boolean
            required:
              - operation
              - locationName
        locked:
          type: boolean
          description: A flag for marking this path as locked (i.e. to prevent vehicles from using it).
        vehicleEnvelopes:
          type: array
          description: A map of envelope keys to envelopes that vehicles traversing this path may occupy.
          items:
            $ref: "#/components/schemas/PlantModelEnvelope"
        layout:
          type: object
          description: The information regarding the graphical representation of this path.
          properties:
            connectionType:
              type: string
              enum:
                - DIRECT
                - ELBOW
                - SLANTED
                - POLYPATH
                - BEZIER
                - BEZIER_3
            controlPoints:
              type: array
              items:
                $ref: "../schemas/common.yaml#/components/schemas/PlantModelCouple"
            layerId:
              type: integer
              example: 3
        properties:
          type: object
          additionalProperties:
            type: string
          description: The object's additional properties.
          example:
            key1: value1
            key2: value2
      required:
        - name
        - srcPointName
        - destPointName
    PlantModelLocationType:
      title: Location Type
      type: object
      properties:
        name:
          type: string
          description: This location type's name.
          example: some location type
        allowedOperations:
          type: array
          description: The allowed operations for this location type.
          items:
            type: string
            example: [ "some operation", "another operation" ]
        allowedPeripheralOperations:
          type: array
          description: The allowed peripheral operations for this location type.
          items:
            type: string
            example: [ "some peripheral operation", "another peripheral operation" ]
        layout:
          type: object
          description: The information regarding the graphical representation of this location type.
          properties:
            locationRepresentation:
              type: string
              enum:
                - NONE
                - DEFAULT
                - LOAD_TRANSFER_GENERIC
                - LOAD_TRANSFER_ALT_1
                - LOAD_TRANSFER_ALT_2
                - LOAD_TRANSFER_ALT_3
                - LOAD_TRANSFER_ALT_4
                - LOAD_TRANSFER_ALT_5
                - WORKING_GENERIC
                - WORKING_ALT_1
                - WORKING_ALT_2
                - RECHARGE_GENERIC
                - RECHARGE_ALT_1
                - RECHARGE_ALT_2
        properties:
          type: object
          additionalProperties:
            type: string
          description: The object's additional properties.
          example:
            key1: value1
            key2: value2
      required:
        - name
    PlantModelLocation:
      title: Location
      type: object
      properties:
        name:
          type: string
          description: This location's name.
          example: some location
        typeName:
          type: string
          description: The name of this location's type.
          example: some location type
        position:
          $ref: "#/components/schemas/PlantModelTriple"
        links:
          type: array
          description: >-
            The links attaching points to this location.
            This is a map of point names to allowed operations.
          items:
            type: object
            properties:
              pointName:
                type: string
                example: some point
              allowedOperations:
                type: array
                items:
                  type: string
                  example: some operation
        locked:
          type: boolean
          description: A flag for marking this location as locked (i.e. to prevent vehicles from using it).
        layout:
          type: object
          description: The information regarding the graphical representation of this location.
          properties:
            position:
              $ref: "../schemas/common.yaml#/components/schemas/PlantModelCouple"
            labelOffset:
              $ref: "../schemas/common.yaml#/components/schemas/PlantModelCouple"
            locationRepresentation:
              type: string
              enum:
                - NONE
                - DEFAULT
                - LOAD_TRANSFER_GENERIC
                - LOAD_TRANSFER_ALT_1
                - LOAD_TRANSFER_ALT_2
                - LOAD_TRANSFER_ALT_3
                - LOAD_TRANSFER_ALT_4
                - LOAD_TRANSFER_ALT_5
                - WORKING_GENERIC
                - WORKING_ALT_1
                - WORKING_ALT_2
                - RECHARGE_GENERIC
                - RECHARGE_ALT_1
                - RECHARGE_ALT_2
            layerId:
              type: integer
              example: 3
        properties:
          type: object
          additionalProperties:
            type: string
          description: The object's additional properties.
          example:
            key1: value1
            key2: value2
      required:
        - name
        - typeName
        - position
    PlantModelBlock:
      title: Block
      type: object
      properties:
        name:
          type: string
          description: This block's name.
          example: some block
        type:
          type: string
          description: This block's type.
          enum:
            - SINGLE_VEHICLE_ONLY
            - SAME_DIRECTION_ONLY
        memberNames:
          type: array
          items:
            type: string
          description: This block's member names.
          example: [ "Path-AB", "Path-BC" ]
        layout:
          type: object
          description: The information regarding the graphical representation of this block.
          properties:
            color:
              type: string
              pattern: ^#([A-Fa-f0-9]{6})$
              example: "#FF0000"
        properties:
          type: object
          additionalProperties:
            type: string
          description: The object's additional properties.
          example:
            key1: value1
            key2: value2
      required:
        - name
    PlantModelVehicle:
      title: Vehicle
      type: object
      properties:
        name:
          type: string
          description: This vehicle's name.
          example: some vehicle
        boundingBox:
          $ref: "../schemas/common.yaml#/components/schemas/BoundingBox"
        energyLevelCritical:
          type: integer
          description: The energy level value (in %) at/below which the vehicle _must_ be recharged.
          example: 15
        energyLevelGood:
          type: integer
          description: The energy level value (in %) at/above which the vehicle _should not_ be recharged.
          example: 60
        energyLevelFullyRecharged:
          type: integer
          description: The energy level value (in %) at/above which the vehicle is considered fully recharged, i.e. _should_ stop recharging.
          example: 90
        energyLevelSufficientlyRecharged:
          type: integer
          description: The energy level value (in %) at/above which the vehicle is considered sufficiently recharged, i.e. _may_ stop recharging.
          example: 50
        maxVelocity:
          type: integer
          description: The vehicle's maximum velocity (in mm/s).
          example: 2000
        maxReverseVelocity:
          type: integer
          description: The vehicle's maximum reverse velocity (in mm/s).
          example: 733
        layout:
          type: object
          description: The information regarding the graphical representation of this vehicle.
          properties:
            routeColor:
              type: string
              pattern: ^#([A-Fa-f0-9]{6})$
              example: "#00FF00"
        properties:
          type: object
          additionalProperties:
            type: string
          description: The object's additional properties.
          example:
            key1: value1
            key2: value2
      required:
        - name
    PlantModelVisualLayout:
      title: Visual Layout
      type: object
      properties:
        name:
          type: string
          description: This visual layout's name.
          example: some visual layout
        scaleX:
          type: number
          description: This layout's scale on the X axis (in mm/pixel).
          example: 50.0
        scaleY:
          type: number
          description: This layout's scale on the Y axis (in mm/pixel).
          example: 50.0
        layers:
          type: array
          description: This layout's layers.
          items:
            $ref: "#/components/schemas/PlantModelLayer"
        layerGroups:
          type: array
          description: The layout's layer groups.
          items:
            $ref: "#/components/schemas/PlantModelLayerGroup"
        properties:
          type: object
          additionalProperties:
            type: string
          description: The object's additional properties.
          example:
            key1: value1
            key2: value2
      required:
        - name
    PlantModelTriple:
      title: Triple
      type: object
      properties:
        x:
          type: integer
          format: int64
          description: The Triple's x value.
          example: 1500
        y:
          type: integer
          format: int64
          description: The Triple's y value.
          example: 2000
        z:
          type: integer
          format: int64
          description: The Triple's z value.
          example: 500
      required:
        - x
        - y
        - z
    PlantModelEnvelope:
      title:  Envelope
      type: object
      properties:
        envelopeKey:
          type: string
          description: This envelope's key.
          example: envelopeType-01
        vertices:
          type: array
          description: The sequence of vertices this envelope consists of.
          items:
            $ref: "../schemas/common.yaml#/components/schemas/PlantModelCouple"
          example:
            - x: 1500
              y: 1750
            - x: 1600
              y: 1820
            - x: 1700
              y: 1890
      required:
        - envelopeKey
        - vertices
    PlantModelLayer:
      title: Layer
      type: object
      properties:
        id:
          type: integer
          description: The unique ID of this layer.
          example: 0
        ordinal:
          type: integer
          description: >-
            The ordinal of this layer.
            Layers with a higher ordinal are positioned above layers with a lower ordinal.
          example: 0
        visible:
          type: boolean
          description: Whether this layer is visible or not.
        name:
          type: string
          description: The name of this layer.
          example: some layer
        groupId:
          type: integer
          description: The ID of the layer group this layer is assigned to.
          example: 0
      required:
        - id
        - ordinal
        - visible
        - name
        - groupId
    PlantModelLayerGroup:
      title: Layer Group
      type: object
      properties:
        id:
          type: integer
          description: The unique ID of this layer group.
          example: 0
        name:
          type: string
          description: The name of this layer group.
          example: some layer
        visible:
          description: Whether this layer group is visible or not.
          type: boolean
      required:
        - id
        - name
        - visible
    TopologyUpdateRequest:
      title: TopologyUpdateRequest
      type: object
      additionalProperties: false
      properties:
        paths:
          type: array
          items:
            type: string
          description: >-
            The names of the paths to update in the routing topology.
            An empty list of paths causes the entire routing topology to be updated.
          example: [ Path-0042--0043, Path-0041--0042 ]
      required:
        - paths
